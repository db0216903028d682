"""
Named simulation scenarios: the paper's studies as parameter overrides of the three nodes.

A scenario is only parameters (for ``controller``, ``trajectory_publisher`` and
``sim_platform``), so that ``wheelchair-sim``, ``wheelchair-bringup`` and the tuner run the same
thing, and a params file can change any of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import NODE_SPECS
from wheelchair_control.core.params import params_for_node


@dataclass(frozen=True)
class Scenario:
    """
    A scenario: overrides per node, the control period, and the paper's figures if any.

    ``paper`` maps controller type to ``{'mse_x': ..., 'mse_y': ..., 'mse_theta': ...}``.
    """

    name: str
    description: str
    dt_s: float
    overrides: Mapping[str, Mapping[str, Any]]
    paper: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    paper_source: str = ''


# Table 2, with theta(0) = (1, lambda) for ITC too: velocity feedback from the first step (the
# paper's section 3.4 item 4 allows any theta(0); its simulation's theta2(0) = 0 leaves the
# offsets of a start transient to slow adaptation).
_CHAIR_CONTROLLER = {
    'itc.theta_init': [1.0, 1.0, 1.0, 1.0],
    'itc.k_x': 0.5, 'itc.k_y': 0.5, 'bias.v_b_mps': 0.01, 'bias.omega_b_radps': 0.11,
    'limits.linear.max_acceleration': 1.5, 'limits.linear.max_deceleration': 2.0,
    'limits.angular.max_acceleration': 3.0,
}
# The chair's bias (Table 2, measured with the wheels lifted) acts on the motion, unseen by
# the encoders, as in the paper's model; it wanders slowly about its mean.
_CHAIR_PLATFORM = {'model': 'physical', 'bias.kind': 'ou', 'bias.mean_v_mps': 0.01,
                   'bias.mean_omega_radps': 0.11, 'bias.std_v_mps': 0.01,
                   'bias.std_omega_radps': 0.02, 'bias.ou_tau_s': 2.0}

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        'paper-table1',
        'Section 4.1.1: a = 0.25 m, white bias N(0, 0.1) m/s and N(0.1, 0.1) rad/s drawn every '
        'step, 10 s of line at 0.4 m/s then one circle at 0.4 rad/s, dt 0.1 s',
        0.1,
        {'controller': {},
         'trajectory_publisher': {'trajectory.type': 'line_then_circle'},
         'sim_platform': {'model': 'paper', 'bias.kind': 'white'}},
        paper={'ktc': {'mse_x': 0.0135, 'mse_y': 0.0190, 'mse_theta': 0.0061},
               'itc': {'mse_x': 5.53e-4, 'mse_y': 1.30e-4, 'mse_theta': 1.93e-4}},
        paper_source='Table 1 (simulation)'),
    Scenario(
        'line',
        'Section 4.2.2 on the physical model: 7 m line at 0.45 m/s, Table 2 gains, 77 kg user, '
        'casters perpendicular at start',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'line', 'trajectory.speed_mps': 0.45,
                                  'trajectory.length_m': 7.0, 'trajectory.ramp_s': 1.0},
         'sim_platform': dict(_CHAIR_PLATFORM)},
        paper={'ktc': {'mse_x': 0.3133, 'mse_y': 0.4251, 'mse_theta': 0.0240},
               'itc': {'mse_x': 0.3096, 'mse_y': 0.0215, 'mse_theta': 0.0016}},
        paper_source='Table 3 (experiment on the chair)'),
    Scenario(
        'arc',
        'Section 4.2.3 on the physical model: v 0.45 m/s, omega 0.30 rad/s for one turn',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'arc', 'trajectory.speed_mps': 0.45,
                                  'trajectory.omega_radps': 0.30,
                                  'trajectory.duration_s': 21.0, 'trajectory.ramp_s': 1.0},
         'sim_platform': dict(_CHAIR_PLATFORM)},
        paper={'ktc': {'mse_x': 0.2723, 'mse_y': 0.5460, 'mse_theta': 0.0576},
               'itc': {'mse_x': 0.12564, 'mse_y': 0.0887, 'mse_theta': 0.0557}},
        paper_source='Table 4 (experiment on the chair)'),
    Scenario(
        'incline',
        'Section 4.2.4 on the physical model: 10 m line at 0.45 m/s over a 2.5 cm step and '
        '+/-10 % inclines',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'line', 'trajectory.speed_mps': 0.45,
                                  'trajectory.length_m': 10.0, 'trajectory.ramp_s': 1.0},
         'sim_platform': dict(_CHAIR_PLATFORM, **{'physical.course': 'incline'})},
        paper={'itc': {'mse_x': 0.0552, 'mse_y': 0.0488, 'mse_theta': 0.0020}},
        paper_source='Section 4.2.4 (experiment, ITC only)'),
    Scenario(
        'figure-eight',
        'Two 1.5 m loops in opposite senses at 0.45 m/s with continuous curvature, physical '
        'model',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'figure_eight',
                                  'trajectory.speed_mps': 0.45, 'trajectory.radius_m': 1.5,
                                  'trajectory.ramp_s': 1.0},
         'sim_platform': dict(_CHAIR_PLATFORM)}),
    Scenario(
        'reversing',
        'Forward 2 m, stop, back 1.5 m at 0.3 m/s (a lift or a doorway), physical model',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'reversing', 'trajectory.speed_mps': 0.3,
                                  'trajectory.ramp_s': 1.5},
         'sim_platform': dict(_CHAIR_PLATFORM)}),
    Scenario(
        'waypoints',
        'A continuous-curvature spline through four waypoints at 0.45 m/s, physical model',
        0.1,
        {'controller': dict(_CHAIR_CONTROLLER),
         'trajectory_publisher': {'trajectory.type': 'waypoints', 'trajectory.speed_mps': 0.45,
                                  'trajectory.ramp_s': 2.0},
         'sim_platform': dict(_CHAIR_PLATFORM)}),
)}


def get_scenario(name: str) -> Scenario:
    """Return the scenario called ``name`` or raise :class:`ConfigError` listing them."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f'unknown scenario {name!r}; choose from '
                          f'{", ".join(SCENARIOS)}') from None


def resolve_scenario(scenario: Scenario, params_files: Iterable[str] = (),
                     dt_s: float | None = None,
                     initial_pose: tuple[float, float, float] | None = None,
                     extra: Mapping[str, Mapping[str, Any]] | None = None
                     ) -> dict[str, dict[str, Any]]:
    """
    Return the resolved parameters of the three nodes for ``scenario``.

    Precedence, lowest first: spec defaults, scenario overrides, params files, ``dt_s`` /
    ``initial_pose``, then ``extra``.  The control period sets the controller's
    ``control_period_s`` and the platform's ``rate_hz`` together.
    """
    files = list(params_files)
    dt = scenario.dt_s if dt_s is None else dt_s
    out: dict[str, dict[str, Any]] = {}
    for node, spec in NODE_SPECS.items():
        values: dict[str, Any] = dict(scenario.overrides.get(node, {}))
        values.update(params_for_node(files, node))
        if node == 'controller' and (dt_s is not None or 'control_period_s' not in values):
            values['control_period_s'] = dt
        if node == 'sim_platform':
            if dt_s is not None or 'rate_hz' not in values:
                values['rate_hz'] = 1.0 / dt
            if initial_pose is not None:
                values['initial_pose'] = list(initial_pose)
        if extra and node in extra:
            values.update(extra[node])
        out[node] = spec.resolve(values, allow_unknown=False)
    # one geometry for the three nodes
    a_values = {out[n]['geometry.a_m'] for n in out}
    if len(a_values) != 1:
        raise ConfigError("parameter 'geometry.a_m' differs between the nodes: "
                          f'{sorted(a_values)}')
    return out
