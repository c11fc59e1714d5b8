"""Robot drivers behind one interface (``twin.drivers.base.Driver``), chosen by the ``type``
key of a setup file's ``driver`` section, and composed in one place: ``create_driver``."""
from __future__ import annotations

import importlib
import logging

from twin.config import ConfigError, SetupConfig
from twin.drivers.base import Driver, DriverDecorator, DriverError, ExecutionResult

log = logging.getLogger(__name__)

#: driver type -> "module:Class".  Real-robot drivers import their SDKs only when selected.
DRIVERS = {
    "sim": "twin.sim.driver:SimBaxter",
    "baxter": "twin.drivers.baxter:BaxterDriver",
}


def driver_class(type_name: str) -> type[Driver]:
    """The driver class registered under ``type_name``.

    Raises:
        ConfigError: unknown type (lists the known ones).
    """
    if type_name not in DRIVERS:
        raise ConfigError(f"unknown driver type {type_name!r}; known types are {sorted(DRIVERS)}")
    module, cls = DRIVERS[type_name].split(":")
    return getattr(importlib.import_module(module), cls)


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
    hidden twin of ``setup``'s robot and scene, owned by the wrapper).

    Raises:
        ConfigError: ``driver.preview_options`` that ``TwinPreview`` does not take.
    """
    from twin.sim.preview import PreviewDriver, TwinPreview
    from twin.sim.world import World

    own_world = world is None
    if own_world:
        world = World(setup.robot, setup.scene)
    if setup.camera.housing and world.camera_body is None:
        # The camera on its torso mount, where the calibration says it is: the preview refuses
        # trajectories that would run the arm into it.
        world.add_camera_body(setup.extrinsics().matrix, collide=True)
    try:
        check = TwinPreview(world, workspace=setup.workspace, **dict(setup.driver.preview_options))
    except (TypeError, ValueError) as exc:
        if own_world:
            world.close()
        raise ConfigError(f"{setup.source}: driver: preview_options: {exc}") from None
    return PreviewDriver(inner, check, owns_world=own_world)


__all__ = ["DRIVERS", "Driver", "DriverDecorator", "DriverError", "ExecutionResult", "create_driver",
           "driver_class", "with_preview"]
