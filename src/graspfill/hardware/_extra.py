"""Lazy imports of the optional hardware drivers, with the one-line fix when they are missing."""

from __future__ import annotations

import importlib
from types import ModuleType

from graspfill.errors import HardwareError

INSTALL_HINT = "pip install 'graspfill[hardware]'"


def require(module: str, package: str) -> ModuleType:
    """Import a driver module; a missing one is a HardwareError that says which package and how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise HardwareError(
            f"{package} is not installed (cannot import {module}: {exc.msg}); install it with: {INSTALL_HINT}"
        ) from None
