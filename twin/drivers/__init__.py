"""Robot drivers behind one interface (``twin.drivers.base.Driver``), chosen by the ``type``
key of a setup file's ``driver`` section."""
from __future__ import annotations

import importlib

from twin.config import ConfigError, SetupConfig
from twin.drivers.base import Driver, DriverError, ExecutionResult

#: driver type -> "module:Class".  Real-robot drivers import their SDKs only when selected.
DRIVERS = {
    "sim": "twin.sim.driver:SimBaxter",
    "baxter": "twin.drivers.baxter:BaxterDriver",
}


def driver_class(type_name: str):
    """The driver class registered under ``type_name``.

    Raises:
        ConfigError: unknown type (lists the known ones).
    """
    if type_name not in DRIVERS:
        raise ConfigError(f"unknown driver type {type_name!r}; known types are {sorted(DRIVERS)}")
    module, cls = DRIVERS[type_name].split(":")
    return getattr(importlib.import_module(module), cls)


def create_driver(setup: SetupConfig, **context) -> Driver:
    """Build the driver a setup file asks for; ``context`` passes e.g. the twin's ``world``."""
    return driver_class(setup.driver.type).from_setup(setup, **context)


__all__ = ["DRIVERS", "Driver", "DriverError", "ExecutionResult", "create_driver", "driver_class"]
