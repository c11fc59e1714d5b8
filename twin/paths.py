"""Where the project's resources live: the repository folders and installed packages."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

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
