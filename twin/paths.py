"""Where the project's resources live: the repository folders and installed packages."""
from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable

#: The repository root (the folder holding ``setup.py``, ``robots/``, ``objects/`` ...).
ROOT = Path(__file__).resolve().parents[1]
ROBOTS_DIR = ROOT / "robots"
OBJECTS_DIR = ROOT / "objects"
CALIBRATION_DIR = ROOT / "calibration"
CONFIGS_DIR = ROOT / "configs"
CHECKPOINTS_DIR = ROOT / "checkpoints"


def package_share(package: str) -> Path:
    """Return the data ("share") folder that a PyPI package installs.

    ``example-robot-data`` is packaged with cmeel and puts its robots under
    ``<site-packages>/cmeel.prefix/share/example-robot-data``.

    Raises:
        FileNotFoundError: the package is not installed, with what to install.
    """
    candidates = []
    for entry in sys.path:
        if not entry:
            continue
        base = Path(entry)
        candidates += [base / "cmeel.prefix" / "share" / package, base / "share" / package]
    candidates.append(Path(sys.prefix) / "share" / package)
    for c in candidates:
        if c.is_dir():
            return c
    module = package.replace("-", "_")
    if importlib.util.find_spec(module) is not None:
        spec = importlib.util.find_spec(module)
        if spec.origin:
            here = Path(spec.origin).parent
            if here.is_dir():
                return here
    raise FileNotFoundError(
        f"the data of package {package!r} was not found (looked in {candidates[0]} and "
        f"{len(candidates) - 1} other places); install it with `pip install {package}`"
    )


def pybullet_data_dir() -> Path:
    """Return the ``pybullet_data`` folder (meshes and URDFs that ship with pybullet)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def user_temp_dir(name: str) -> Path:
    """``twin_<name>-<uid>`` in the system's temporary folder (made): files made once and kept
    for the next process.  One folder per user: another's is not ours to write."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = Path(tempfile.gettempdir()) / f"twin_{name}-{uid}"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_whole(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """Write ``path`` with ``write`` (given the open binary file) under a name of this writer's
    own beside it, then rename it into place: processes at once (pytest's workers) never read a
    half-written file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
