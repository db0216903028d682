"""
Named simulation scenarios: a trajectory and a plant, run with the shipped params files.

A scenario loads the shipped ``config/`` files as they are, the chair's
(``controller_chair.yaml``, ``trajectory_publisher_chair.yaml``, ``sim_platform_chair.yaml``)
for a scenario that stands for the chair, the paper's simulation files (``controller.yaml``,
``trajectory_publisher.yaml``, ``sim_platform.yaml``) for the paper's simulation study.  On top
of them it picks only the trajectory (``trajectory_publisher`` values) and the plant (a name of
:mod:`wheelchair_control.core.plants`, ``sim_platform`` values): it carries no controller
values, so what runs is what ships, and ``wheelchair-sim``, ``wheelchair-bringup`` and the
tuner run the same thing.  A params file given by the user can change any of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

from wheelchair_control.core.config_files import config_path
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import NODE_SPECS
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.plants import get_plant

#: The shipped params files of the chair, read in this order.
CHAIR_FILES = ('controller_chair.yaml', 'trajectory_publisher_chair.yaml',
               'sim_platform_chair.yaml')
#: The shipped params files of the paper's simulation study (section 4.1).
PAPER_FILES = ('controller.yaml', 'trajectory_publisher.yaml', 'sim_platform.yaml')


@dataclass(frozen=True)
class Scenario:
    """
    A scenario: shipped params files, a trajectory, a plant, and the paper's figures if any.

    ``files`` are names in ``config/``; ``trajectory`` are ``trajectory_publisher`` values over
    them; ``plant`` names a :class:`~wheelchair_control.core.plants.Plant` (None: the files'
    platform as it is).  ``paper`` maps controller type to ``{'mse_x': ..., 'mse_y': ...,
    'mse_theta': ...}``.
    """

    name: str
    description: str
    dt_s: float
    files: tuple[str, ...]
    trajectory: Mapping[str, Any] = field(default_factory=dict)
    plant: str | None = None
    paper: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    paper_source: str = ''

    @property
    def for_chair(self) -> bool:
        """Return whether the scenario stands for the chair (runs the chair's params files)."""
        return self.files == CHAIR_FILES


_LINE = {'trajectory.type': 'line', 'trajectory.speed_mps': 0.45, 'trajectory.length_m': 7.0,
         'trajectory.ramp_s': 1.0}

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        'paper-table1',
        'Section 4.1.1: a = 0.25 m, white bias N(0, 0.1) m/s and N(0.1, 0.1) rad/s drawn every '
        'step, 10 s of line at 0.4 m/s then one circle at 0.4 rad/s, dt 0.1 s',
        0.1, PAPER_FILES, {'trajectory.type': 'line_then_circle'},
        paper={'ktc': {'mse_x': 0.0135, 'mse_y': 0.0190, 'mse_theta': 0.0061},
               'itc': {'mse_x': 5.53e-4, 'mse_y': 1.30e-4, 'mse_theta': 1.93e-4}},
        paper_source='Table 1 (simulation)'),
    Scenario(
        'line',
        'Section 4.2.2 on the physical model: 7 m line at 0.45 m/s, the shipped chair files, '
        '77 kg user, casters perpendicular at start',
        0.1, CHAIR_FILES, _LINE, 'chair',
        paper={'ktc': {'mse_x': 0.3133, 'mse_y': 0.4251, 'mse_theta': 0.0240},
               'itc': {'mse_x': 0.3096, 'mse_y': 0.0215, 'mse_theta': 0.0016}},
        paper_source='Table 3 (experiment on the chair)'),
    Scenario(
        'arc',
        'Section 4.2.3 on the physical model: v 0.45 m/s, omega 0.30 rad/s for one turn',
        0.1, CHAIR_FILES,
        {'trajectory.type': 'arc', 'trajectory.speed_mps': 0.45, 'trajectory.omega_radps': 0.30,
         'trajectory.duration_s': 21.0, 'trajectory.ramp_s': 1.0}, 'chair',
        paper={'ktc': {'mse_x': 0.2723, 'mse_y': 0.5460, 'mse_theta': 0.0576},
               'itc': {'mse_x': 0.12564, 'mse_y': 0.0887, 'mse_theta': 0.0557}},
        paper_source='Table 4 (experiment on the chair)'),
    Scenario(
        'incline',
        'Section 4.2.4 on the physical model: 10 m line at 0.45 m/s over a 2.5 cm step and '
        '+/-10 % inclines',
        0.1, CHAIR_FILES, dict(_LINE, **{'trajectory.length_m': 10.0}), 'incline',
        paper={'itc': {'mse_x': 0.0552, 'mse_y': 0.0488, 'mse_theta': 0.0020}},
        paper_source='Section 4.2.4 (experiment, ITC only)'),
    Scenario(
        'figure-eight',
        'Two 1.5 m loops in opposite senses at 0.45 m/s with continuous curvature, physical '
        'model',
        0.1, CHAIR_FILES,
        {'trajectory.type': 'figure_eight', 'trajectory.speed_mps': 0.45,
         'trajectory.radius_m': 1.5, 'trajectory.ramp_s': 1.0}, 'chair'),
    Scenario(
        'reversing',
        'Forward 2 m, stop, back 1.5 m at 0.3 m/s (a lift or a doorway), physical model',
        0.1, CHAIR_FILES,
        {'trajectory.type': 'reversing', 'trajectory.speed_mps': 0.3, 'trajectory.ramp_s': 1.5},
        'chair'),
    Scenario(
        'waypoints',
        'A continuous-curvature spline through four waypoints at 0.45 m/s, physical model',
        0.1, CHAIR_FILES,
        {'trajectory.type': 'waypoints', 'trajectory.speed_mps': 0.45, 'trajectory.ramp_s': 2.0},
        'chair'),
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
                     extra: Mapping[str, Mapping[str, Any]] | None = None,
                     plant: str | None = None) -> dict[str, dict[str, Any]]:
    """
    Return the resolved parameters of the three nodes for ``scenario``.

    Precedence, lowest first: spec defaults, the scenario's shipped files, its trajectory,
    the plant (``plant`` if given, else the scenario's), the user's ``params_files``,
    ``dt_s`` / ``initial_pose``, then ``extra``.  The control period sets the controller's
    ``control_period_s`` and the platform's ``rate_hz`` together.
    """
    shipped = [config_path(name) for name in scenario.files]
    files = list(params_files)
    dt = scenario.dt_s if dt_s is None else dt_s
    plant_name = plant if plant is not None else scenario.plant
    plant_values = get_plant(plant_name).overrides if plant_name is not None else {}
    out: dict[str, dict[str, Any]] = {}
    for node, spec in NODE_SPECS.items():
        values: dict[str, Any] = params_for_node(shipped, node)
        if node == 'trajectory_publisher':
            values.update(scenario.trajectory)
        if node == 'sim_platform':
            values.update(plant_values)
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
