"""
Named plant variants: the chair the controller did not design for, as ``sim_platform`` params.

A plant is a set of ``sim_platform`` parameter values applied over the shipped
``config/sim_platform_chair.yaml`` (the physical chair model with its 77 kg user, unmatched PI
drives and the chair's slowly wandering bias).  Every feature a variant switches on is a
parameter of the ``sim_platform`` spec, off by default, so a params file selects the same plant
for the node (``ros2 run ... sim_platform --params-file``) and ``wheelchair-sim --plant NAME``
selects it by name.  ``wheelchair-sim --list-plants`` prints each with its parameters.

The families (issue 10's robustness matrix): the paper's unicycle; the physical chair;
velocity-controlled drives with a first-order lag of 0.1-0.4 s; slower PI drive loops that hit
their force limit; users of 50 and 150 kg; a 150 kg user on a lighter chair; mass and yaw
inertia 2.5 times what the drives are tuned for; a second dynamic structure (the velocity-level
model of De La Cruz and Carelli, 2008, with their identified parameters); a 20 % left/right
drive gain mismatch; a slip patch and caster disturbance; the paper's inclined course;
constant, drifting and white bias; pose and odometry 25 and 50 ms old.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from wheelchair_control.core.errors import ConfigError


@dataclass(frozen=True)
class Plant:
    """A plant variant: ``sim_platform`` values over the chair's params file."""

    name: str
    family: str
    description: str
    overrides: Mapping[str, Any]


def _lag(tau_s: float) -> dict[str, Any]:
    return {'model': 'paper', 'paper.tau_v_s': tau_s, 'paper.tau_omega_s': tau_s}


PLANTS: dict[str, Plant] = {p.name: p for p in (
    Plant('chair', 'chair', 'the physical chair model as shipped (config/sim_platform_chair.yaml)',
          {}),
    Plant('paper', 'paper', "the paper's unicycle (v' = u exactly) with the chair's bias",
          {'model': 'paper'}),
    Plant('lag-0.1', 'velocity drive', 'velocity-controlled drives: the integrated command '
          'followed with a 0.1 s first-order lag', _lag(0.1)),
    Plant('lag-0.25', 'velocity drive', 'velocity-controlled drives, 0.25 s lag', _lag(0.25)),
    Plant('lag-0.4', 'velocity drive', 'velocity-controlled drives, 0.4 s lag', _lag(0.4)),
    Plant('pi-slow-sat', 'velocity drive', 'the chair with PI drive loops of 0.35/0.30 s and '
          '80 N per wheel (the force limit bites above about 1 m/s^2)',
          {'physical.motor_tau_left_s': 0.35, 'physical.motor_tau_right_s': 0.30,
           'physical.max_wheel_force_n': 80.0}),
    Plant('user-50kg', 'user mass', 'the chair with a 50 kg user',
          {'physical.user_mass_kg': 50.0}),
    Plant('user-150kg', 'user mass', 'the chair with a 150 kg user (inertia scaled with the '
          'mass)', {'physical.user_mass_kg': 150.0, 'physical.inertia_kgm2': 18.0}),
    Plant('user-150kg-light', 'user mass', 'a 150 kg user on a 40 kg chair (inertia scaled '
          'with the mass)', {'physical.user_mass_kg': 150.0, 'physical.chair_mass_kg': 40.0,
                             'physical.inertia_kgm2': 16.6}),
    Plant('inertia-2.5x', 'inertia', "the chair's mass and yaw inertia 2.5 times what its "
          "drives' loops are tuned for (the loops' gains stay the nominal chair's)",
          {'physical.inertia_factor': 2.5}),
    Plant('velocity-carelli', 'velocity model', 'a second dynamic structure: the '
          'velocity-level model of De La Cruz and Carelli (2008) with their identified '
          'Pioneer 3-DX parameters (time constants 0.26 / 0.23 s, angular gain 0.93), the '
          "chair's bias", {'model': 'velocity'}),
    Plant('gain-20pct', 'gain mismatch', 'left drive gain 0.9, right 1.1: a 20 % mismatch',
          {'physical.motor_gain_left': 0.9, 'physical.motor_gain_right': 1.1}),
    Plant('slip-casters', 'slip and casters', 'left wheel slipping by 20 % from 2 m to 4 m of '
          'travel, casters 3x as stiff at start and a 3 N m random caster torque',
          {'physical.slip_left': 0.2, 'physical.slip_from_m': 2.0, 'physical.slip_to_m': 4.0,
           'physical.caster_torque_nm': 18.0, 'physical.caster_flutter_nm': 3.0}),
    Plant('incline', 'incline', "the paper's course (section 4.2.4): 2.5 cm step, +/-10 % "
          'inclines', {'physical.course': 'incline'}),
    Plant('bias-constant', 'bias', "a constant bias per run, drawn about the chair's means "
          'with standard deviations 0.02 m/s, 0.05 rad/s',
          {'bias.kind': 'constant', 'bias.std_v_mps': 0.02, 'bias.std_omega_radps': 0.05}),
    Plant('bias-drift', 'bias', "the chair's bias with means drifting by 0.002 m/s and "
          '0.005 rad/s per second (+0.1 rad/s over 20 s)',
          {'bias.drift_v_mps_per_s': 0.002, 'bias.drift_omega_radps_per_s': 0.005}),
    Plant('bias-white', 'bias', "white bias drawn every step about the chair's means, the "
          "paper's standard deviations 0.1 m/s, 0.1 rad/s",
          {'bias.kind': 'white', 'bias.std_v_mps': 0.1, 'bias.std_omega_radps': 0.1}),
    Plant('latency-25ms', 'latency', 'pose and odometry 25 ms old',
          {'latency.pose_s': 0.025, 'latency.odom_s': 0.025}),
    Plant('latency-50ms', 'latency', 'pose and odometry 50 ms old',
          {'latency.pose_s': 0.05, 'latency.odom_s': 0.05}),
)}


def get_plant(name: str) -> Plant:
    """Return the plant called ``name`` or raise :class:`ConfigError` listing them."""
    try:
        return PLANTS[name]
    except KeyError:
        raise ConfigError(f'unknown plant {name!r}; choose from {", ".join(PLANTS)}') from None
