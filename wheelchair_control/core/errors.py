"""Typed exceptions of the algorithm layer."""

from __future__ import annotations


class WheelchairControlError(Exception):
    """Base of every exception raised on purpose by wheelchair_control."""


class ConfigError(WheelchairControlError, ValueError):
    """A parameter or a params file is invalid; the message names the parameter and the bound."""


class TrajectoryError(WheelchairControlError, ValueError):
    """A reference trajectory cannot be built from the given description."""
