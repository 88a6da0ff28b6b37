"""Make the process offline-safe and use every core, before torch, ultralytics, matplotlib or MuJoCo load.

`configure()` is idempotent and only sets variables the user has not set. It is called by the CLI and by the
package modules that import heavy libraries, so library users get the same behaviour as CLI users.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

_configured = False

_FONT_CANDIDATES = (
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
)


def portable_path(path: str | Path, root: str | Path) -> str:
    """`path` as results files should record it: relative to the repository `root`, with `data/` for the data
    folder (often a link to another disk); unchanged when it lies outside both."""
    root = Path(root)
    p = Path(path)
    for base, name in (((root / "data").resolve(), "data"), (root.resolve(), "")):
        try:
            rel = p.resolve().relative_to(base)
        except ValueError:
            continue
        return str(Path(name) / rel) if name else str(rel)
    return str(p)


def cache_dir() -> Path:
    """Where graspfill keeps tool settings and caches: `$GRASPFILL_CACHE_DIR`, else a per-user temp folder."""
    root = os.environ.get("GRASPFILL_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        path = Path(tempfile.gettempdir()) / f"graspfill-{uid}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def cpu_threads() -> int:
    """Threads for torch and OpenMP: `$GRASPFILL_THREADS` or every core this process may use."""
    env = os.environ.get("GRASPFILL_THREADS")
    if env and env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _find_font() -> Path | None:
    for candidate in _FONT_CANDIDATES:
        if Path(candidate).is_file():
            return Path(candidate)
    try:  # matplotlib ships DejaVu Sans; it is a dependency of ultralytics anyway
        import importlib.util

        spec = importlib.util.find_spec("matplotlib")
        if spec and spec.origin:
            font = Path(spec.origin).parent / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
            if font.is_file():
                return font
    except (ImportError, ValueError):
        pass
    return None


def _install_ultralytics_fonts(config_dir: Path) -> None:
    """ultralytics downloads Arial.ttf on first plot/label use unless a font is already there."""
    target_dir = config_dir / "Ultralytics"
    target_dir.mkdir(parents=True, exist_ok=True)
    font = _find_font()
    if font is None:
        return
    for name in ("Arial.ttf", "Arial.Unicode.ttf"):
        target = target_dir / name
        if not target.exists():
            shutil.copyfile(font, target)


def configure() -> None:
    """Set thread counts, offline switches and cache folders (only where the user has not set them)."""
    global _configured
    if _configured:
        return
    threads = str(cpu_threads())
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, threads)
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_VERBOSE", "False")
    # ultralytics then unpickles checkpoints (training's last.pt, a trusted .pt) with torch's weights_only loader
    # and an allow-list of model classes, so a checkpoint cannot run code (read when ultralytics is imported).
    os.environ.setdefault("ULTRALYTICS_SAFE_LOAD", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    base = cache_dir()
    for var, sub in (
        ("YOLO_CONFIG_DIR", "ultralytics"),
        ("MPLCONFIGDIR", "matplotlib"),
        ("TORCHINDUCTOR_CACHE_DIR", "torchinductor"),
        ("TORCH_HOME", "torch"),
    ):
        if var not in os.environ:
            path = base / sub
            path.mkdir(parents=True, exist_ok=True)
            os.environ[var] = str(path)
    _install_ultralytics_fonts(Path(os.environ["YOLO_CONFIG_DIR"]))
    os.environ.setdefault("MPLBACKEND", "Agg")
    _configured = True


def configure_torch() -> None:
    """Use every core in torch (ultralytics sets torch to one thread on CPU when it loads)."""
    configure()
    import torch

    torch.set_num_threads(cpu_threads())
    preload_triton()


def preload_triton() -> None:
    """Import triton (if torch ships it) before any MuJoCo render.

    torch imports triton lazily (through torch._dynamo, e.g. when ultralytics first loads torchvision.ops); if that
    happens after Mesa's EGL/OSMesa driver has loaded its LLVM, triton's own LLVM clashes with it and the process
    dies with a segmentation fault. Loaded first, both coexist.
    """
    with contextlib.suppress(ImportError):
        import triton  # noqa: F401


def configure_ultralytics() -> None:
    """Call after `import ultralytics`: keep its settings offline and its CPU path on every core."""
    configure()
    from ultralytics.utils import SETTINGS, torch_utils

    torch_utils.NUM_THREADS = cpu_threads()
    with contextlib.suppress(Exception):  # older settings schemas: not worth failing over
        SETTINGS.update({"sync": False, "hub": False})
    configure_torch()
