"""Robot drivers behind one interface (``twin.drivers.base.Driver``), chosen by the ``type``
key of a setup file's ``driver`` section, and composed in one place: ``create_driver``
(``twin.drivers.compose``, which reaches the twin's driver and preview by name only)."""
from __future__ import annotations

from twin.drivers.base import Driver, DriverDecorator, DriverError, ExecutionResult
from twin.drivers.compose import DRIVERS, PREVIEW, create_driver, driver_class, with_preview

__all__ = ["DRIVERS", "Driver", "DriverDecorator", "DriverError", "ExecutionResult", "PREVIEW", "create_driver",
           "driver_class", "with_preview"]
