"""
Make the small sample bags of ``bags/``: ``python -m wheelchair_control.offline.sample_bags DIR``.

Each bag is a core closed-loop simulation (:func:`wheelchair_control.core.runner.run_once`)
written with the topics ``wheelchair-bringup sim --record`` records (see
:func:`~wheelchair_control.offline.bag_writer.sim_run_messages`), or a wheels-lifted
calibration run.  Deterministic: the same seeds give the same bags.  ROS-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import sys
from typing import Any, Mapping, Sequence

from wheelchair_control.core.params import write_params_file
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
    SampleBag('paper_itc_line_circle', 'paper-table1', 'itc', 0, 'mcap',
              'paper-table1 (10 s line then one circle, white bias), ITC, default params'),
    SampleBag('paper_ktc_line_circle', 'paper-table1', 'ktc', 0, 'mcap',
              'paper-table1, KTC (controller_type ktc), default params'),
    SampleBag('chair_itc_line', 'line', 'itc', 0, 'sqlite3',
              'line scenario on the physical chair model (7 m at 0.45 m/s), ITC, Table 2 '
              'gains; sqlite3 storage in the layout ROS 2 Humble writes', humble=True),
    SampleBag('chair_itc_arc', 'arc', 'itc', 0, 'mcap',
              'arc scenario on the physical chair model (0.45 m/s, 0.30 rad/s), ITC, '
              'Table 2 gains'),
)

#: The calibration run: drive gains and time constant, bias seen by the lifted wheels.
CALIBRATION = dict(dt_s=0.1, duration_s=40.0, k_v=1.2, k_w=0.9, tau_s=0.15, v_b_mps=0.01,
                   omega_b_radps=0.11, noise=0.002, seed=0)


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
    for sample in SAMPLES:
        print(make_sample(sample, directory, force))
    print(make_calibration(directory, force))
    return 0


if __name__ == '__main__':
    sys.exit(main())
