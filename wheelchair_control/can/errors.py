"""Typed exceptions of the CAN layer."""

from __future__ import annotations

from wheelchair_control.core.errors import WheelchairControlError


class CanLayerError(WheelchairControlError, RuntimeError):
    """Base of the errors raised on purpose by :mod:`wheelchair_control.can`."""


class DriveConfigError(CanLayerError):
    """A drive could not be configured (SDO abort, wrong device, mismatched resolution)."""


class DriveTimeoutError(CanLayerError, TimeoutError):
    """A drive did not answer, boot or reach a state within its timeout."""


class DriveFaultError(CanLayerError):
    """A drive is in Fault, sent an EMCY or lost its heartbeat."""


class BusError(CanLayerError):
    """The CAN bus refused a frame or went bus-off."""
