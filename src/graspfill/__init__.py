"""graspfill: vision-guided grasping and blast-hole charging of emulsion-explosive cartridges."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graspfill")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
