"""Typed exceptions of the offline layer; each message is one line that names the problem."""

from __future__ import annotations

from wheelchair_control.core.errors import WheelchairControlError


class OfflineError(WheelchairControlError):
    """Base of the errors the offline tools report as one line and a non-zero exit."""


class BagError(OfflineError, ValueError):
    """A bag cannot be read, lacks a topic, has a wrong message type or bad stamps."""


class OutputExistsError(OfflineError, FileExistsError):
    """An output file exists and ``--force`` was not given."""


class IdentificationError(OfflineError, ValueError):
    """The bag does not hold enough excitation to identify a parameter."""


class TuningError(OfflineError, ValueError):
    """The tuner cannot run the requested search."""
