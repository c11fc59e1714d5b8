"""Driver composition: the driver a setup file names, built and wrapped as it says.

The one place that reaches the simulation from the robot layer, and only by name: the driver
registry's ``"module:Class"`` strings (``DRIVERS``: the twin's own driver is ``twin.sim.driver``)
and the twin preview's (``PREVIEW``) are imported when a setup selects them, so that importing
the drivers imports no simulator and no PyBullet (tests/test_layers.py allows these string
imports, from this module only).
"""
from __future__ import annotations

import importlib
import logging

from twin.config import ConfigError, SetupConfig
from twin.drivers.base import Driver

log = logging.getLogger(__package__)      # "twin.drivers": the package's logger

#: driver type -> "module:Class".  Real-robot drivers import their SDKs only when selected.
DRIVERS = {
    "sim": "twin.sim.driver:SimBaxter",
    "baxter": "twin.drivers.baxter:BaxterDriver",
}

#: "module:function" building the twin preview around a real robot's driver:
#: ``(setup, inner, world=None) -> Driver`` (``twin.sim.preview.preview_driver``).
PREVIEW = "twin.sim.preview:preview_driver"


def _load(ref: str):
    """The object a ``"module:name"`` reference names, its module imported."""
    module, name = ref.split(":")
    return getattr(importlib.import_module(module), name)


def driver_class(type_name: str) -> type[Driver]:
    """The driver class registered under ``type_name``.

    Raises:
        ConfigError: unknown type (lists the known ones).
    """
    if type_name not in DRIVERS:
        raise ConfigError(f"unknown driver type {type_name!r}; known types are {sorted(DRIVERS)}")
    return _load(DRIVERS[type_name])


def create_driver(setup: SetupConfig, *, world=None, read_only: bool = False) -> Driver:
    """Build the driver a setup file asks for, wrapped as the setup says.

    The twin's own driver (``Driver.is_twin``) runs on ``world`` (required: the caller owns the
    scene).  A real robot's driver is built alone and, unless ``read_only`` or the setup sets
    ``driver.preview: false``, wrapped in the twin preview (``with_preview``), which runs on
    ``world`` when given (e.g. a GUI the user watches) or on a hidden twin of its own.

    Raises:
        ConfigError: unknown driver type, invalid options, no world for the twin.
        DriverError: from the driver (e.g. its SDK is not installed).
    """
    cls = driver_class(setup.driver.type)
    if cls.is_twin:
        if read_only:
            raise ConfigError(f"{setup.source}: the {setup.driver.type} driver is the twin itself: it has no "
                              "read-only mode (mirror a real-robot config)")
        if world is None:
            raise ConfigError(f"{setup.source}: the {setup.driver.type} driver runs on the twin's World: "
                              "pass world=")
        return cls.from_setup(setup, world=world)
    inner = cls.from_setup(setup, read_only=read_only)
    if read_only:
        return inner
    if not setup.driver.preview:
        log.warning("%s: the twin preview is off: trajectories go to the real robot unchecked "
                    "for collisions", setup.source)
        return inner
    return with_preview(setup, inner, world)


def with_preview(setup: SetupConfig, inner: Driver, world=None) -> Driver:
    """``inner`` wrapped in ``twin.sim.preview.PreviewDriver``, checking on ``world`` (default: a
    hidden twin of ``setup``'s robot and scene, owned by the wrapper): ``PREVIEW``.

    Raises:
        ConfigError: ``driver.preview_options`` that ``TwinPreview`` does not take.
        DriverError: PyBullet failed building the twin or its check.
    """
    return _load(PREVIEW)(setup, inner, world)


__all__ = ["DRIVERS", "PREVIEW", "create_driver", "driver_class", "with_preview"]
