"""
Make the ROS-free sample bags of ``bags/``: ``python -m wheelchair_control.offline.sample_bags``.

Most sample bags are recorded with ``wheelchair-bringup sim --record`` (see
:data:`RECORDED` and ``bags/README.md``); this module writes their ``<name>.params.yaml``, and
the two bags the bring-up cannot make: a Humble-layout sqlite3 bag of a core closed-loop
simulation (:func:`wheelchair_control.core.runner.run_once`, with the topics the bring-up
records, :func:`~wheelchair_control.offline.bag_writer.sim_run_messages`) and a wheels-lifted
calibration run.  Deterministic: the same seeds give the same bags.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path
import sys
from typing import Any, Callable, Mapping, Sequence

from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM
from wheelchair_control.core.params import params_for_node, write_params_file
from wheelchair_control.core.runner import control_period, run_once
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline import bag_writer


@dataclass(frozen=True)
class SampleBag:
    """One sample bag: a scenario run (or calibration) and its storage."""

    name: str
    scenario: str
    controller_type: str
    seed: int
    storage: str
    description: str
    humble: bool = False
    extra: Mapping[str, Mapping[str, Any]] | None = None


SAMPLES = (
    SampleBag('chair_itc_line_humble', 'line', 'itc', 0, 'sqlite3',
              'line scenario on the physical chair model (7 m at 0.45 m/s), ITC, Table 2 '
              'gains; sqlite3 storage in the layout ROS 2 Humble writes', humble=True),
)

#: Bags recorded with ``wheelchair-bringup sim --record``: name -> (params files relative to
#: the repository, controller type).  No params files: the bring-up's defaults in config/.
RECORDED: dict[str, tuple[tuple[str, ...], str | None]] = {
    'paper_itc_line_circle': ((), None),
    'paper_ktc_line_circle': ((), 'ktc'),
    'chair_itc_arc': (('config/controller_chair.yaml', 'config/trajectory_publisher_chair.yaml',
                       'config/sim_platform_chair.yaml', 'bags/arc.yaml'), None),
}
DEFAULT_FILES = ('config/controller.yaml', 'config/trajectory_publisher.yaml',
                 'config/sim_platform.yaml')


def write_recorded_params(name: str, repository: Path, force: bool = False) -> Path:
    """
    Write ``bags/<name>.params.yaml``: the resolved params a recorded sample bag was made with.

    The same resolution as the bring-up (params files, then ``--controller``); replay raises
    ``sync_wait_s`` for lockstep bags itself.
    """
    files, controller_type = RECORDED[name]
    paths = [repository / f for f in (files or DEFAULT_FILES)]
    controller = params_for_node(paths, 'controller')
    if controller_type:
        controller['controller_type'] = controller_type
    out = repository / 'bags' / f'{name}.params.yaml'
    if out.exists() and not force:
        raise FileExistsError(f'{out} exists; pass --force')
    write_params_file(out, {
        'controller': CONTROLLER.resolve(controller),
        'sim_platform': SIM_PLATFORM.resolve(params_for_node(paths, 'sim_platform'))},
        f'Params of the sample bag {name}, recorded with wheelchair-bringup sim --record\n'
        f'(params files: {", ".join(files) if files else "the defaults in config/"}'
        f'{", --controller " + controller_type if controller_type else ""}).')
    return out


#: The calibration run: drive gains and time constant, bias seen by the lifted wheels.
CALIBRATION: dict[str, Any] = {'dt_s': 0.1, 'duration_s': 40.0, 'k_v': 1.2, 'k_w': 0.9,
                               'tau_s': 0.15, 'v_b_mps': 0.01, 'omega_b_radps': 0.11,
                               'noise': 0.002, 'seed': 0}


def make_sample(sample: SampleBag, directory: Path, force: bool = False) -> Path:
    """
    Write one sample bag into ``directory`` and return its path.

    Beside it, ``<name>.params.yaml`` holds the controller and sim_platform params it was
    simulated with (what ``wheelchair-replay --params`` needs to reproduce its accel_cmd).
    """
    params = resolve_scenario(get_scenario(sample.scenario), extra=sample.extra)
    dt = control_period(params)
    result = run_once(params, sample.controller_type, sample.seed)
    path = bag_writer.write_messages(directory / sample.name,
                                     bag_writer.sim_run_messages(result, dt),
                                     storage=sample.storage, force=force)
    if sample.humble:
        bag_writer.make_humble_format(path)
    controller = dict(params['controller'], controller_type=sample.controller_type)
    platform = dict(params['sim_platform'], seed=sample.seed)
    write_params_file(directory / f'{sample.name}.params.yaml',
                      {'controller': controller, 'sim_platform': platform},
                      f'Params of the sample bag {sample.name}: {sample.description}.\n'
                      f'Made by python -m wheelchair_control.offline.sample_bags.')
    return path


def make_calibration(directory: Path, force: bool = False) -> Path:
    """Write the wheels-lifted calibration bag into ``directory``."""
    return bag_writer.write_messages(directory / 'calibration_lifted',
                                     bag_writer.lifted_wheels_messages(**CALIBRATION),
                                     force=force)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    force = '--force' in args
    args = [a for a in args if a != '--force']
    directory = Path(args[0] if args else 'bags')
    directory.mkdir(parents=True, exist_ok=True)
    repository = Path(__file__).resolve().parents[2]
    jobs: list[tuple[Path, Callable[[], Path]]] = []
    for sample in SAMPLES:
        jobs.append((directory / sample.name, partial(make_sample, sample, directory, force)))
    jobs.append((directory / 'calibration_lifted', partial(make_calibration, directory, force)))
    for name in RECORDED:
        if (directory / name).exists():
            jobs.append((directory / f'{name}.params.yaml',
                         partial(write_recorded_params, name, repository, force)))
    for target, make in jobs:
        if target.exists() and not force:
            print(f'kept {target} (exists; --force to remake it)')
        else:
            print(f'wrote {make()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
