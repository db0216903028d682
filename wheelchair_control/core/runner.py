"""
Run scenarios closed loop: one controller type, one seed, from resolved parameters.

The shared entry point of ``wheelchair-sim``, the tests and the benchmarks.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from wheelchair_control.core.config import make_controller, make_platform, make_trajectory
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.simulate import run_closed_loop, SimResult


def control_period(params: Mapping[str, Mapping[str, Any]]) -> float:
    """Return the control period [s], checking that controller and platform agree on it."""
    dt = params['controller']['control_period_s']
    rate = params['sim_platform']['rate_hz']
    if abs(dt * rate - 1.0) > 1e-9:
        raise ConfigError(f"parameter 'control_period_s' = {dt:g} s of the controller does "
                          f"not match 'rate_hz' = {rate:g} Hz of sim_platform")
    return dt


def run_once(params: Mapping[str, Mapping[str, Any]], controller_type: str, seed: int,
             progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Simulate the resolved ``params`` with ``controller_type`` (itc/ktc) and ``seed``."""
    dt = control_period(params)
    trajectory = make_trajectory(params['trajectory_publisher'])
    controller = make_controller(params['controller'], controller_type)
    platform = make_platform(params['sim_platform'], seed)
    return run_closed_loop(trajectory, controller, platform, dt, progress=progress)
