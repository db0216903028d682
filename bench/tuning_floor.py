"""
How close comfort-bounded tuning gets to the floors under MSE_x and MSE_y of ``paper-table1``.

    PYTHONPATH=. python bench/tuning_floor.py [--ratios 3,none] [--generations 40]

For each bound (``--max-accel-rms-ratio R``; ``none``: no bound) it runs ``wheelchair-tune
--scenario paper-table1`` (20 training seeds, 20 held-out seeds 0-19, as the README's figure;
the default search: gains, lambda, gamma) and prints the held-out MSE_x and MSE_y beside two
floors on the same seeds:

- ``white``: :mod:`~wheelchair_control.offline.noise_floor`, the bias draw of the step just
  taken, which no causal controller removes whatever it commands;
- ``comfort``: :mod:`~wheelchair_control.offline.comfort_floor`, the least MSE any causal
  controller reaches within the bound's RMS accelerations (the start values' times R), on a
  plant that follows acceleration commands at once.

BENCHMARKS.md ("Tuning at the floor") quotes this run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import tempfile

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.scenarios import get_scenario, resolve_scenario
from wheelchair_control.offline.comfort_floor import comfort_floor
from wheelchair_control.offline.noise_floor import white_bias_floor

SCENARIO = 'paper-table1'
SEEDS = range(20)
DT_S = 0.1
DEFAULT = ('itc.k_x,itc.k_y,mrac.linear.lambda,mrac.linear.gamma,mrac.angular.lambda,'
           'mrac.angular.gamma')


def tune(ratio: float | None, names: str, generations: int, workdir: Path) -> dict:
    """Run wheelchair-tune; return its JSON."""
    tag = f'{ratio or "none"}-{len(names)}'
    out = workdir / f'{tag}.json'
    cmd = [sys.executable, '-m', 'wheelchair_control.cli.tune', '--scenario', SCENARIO,
           '--tune', names, '--generations', str(generations), '--quiet', '--force',
           '--out', str(workdir / f'{tag}.yaml'), '--json', str(out)]
    if ratio is not None:
        cmd += ['--max-accel-rms-ratio', str(ratio)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--ratios', default='3,none')
    parser.add_argument('--generations', type=int, default=40)
    args = parser.parse_args()
    params = resolve_scenario(get_scenario(SCENARIO))
    trajectory = make_trajectory(params['trajectory_publisher'])
    platform = params['sim_platform']
    white = white_bias_floor(trajectory, platform, DT_S, SEEDS)
    print(f'white floor (seeds 0-19): MSE_x {white.mse_x:.3e}  MSE_y {white.mse_y:.3e}')
    print(f'{"bound":>8} {"search":>22} {"MSE_x":>9} {"/white":>7} {"/comfort":>9} '
          f'{"MSE_y":>9} {"/white":>7} {"/comfort":>9} {"comfort floor x, y":>22} '
          f'{"accel RMS v, omega":>20}')
    with tempfile.TemporaryDirectory() as tmp:
        for text in args.ratios.split(','):
            ratio = None if text == 'none' else float(text)
            for label, names in (('gains, lambda, gamma', DEFAULT),):
                result = tune(ratio, names, args.generations, Path(tmp))
                start = result['metrics']['start']['held_out']
                tuned = result['metrics']['tuned']['held_out']
                if ratio is None:  # the floor at what the tuned gains spend
                    budget = (tuned['rms_accel_v'], tuned['rms_accel_omega'])
                else:
                    budget = (ratio * start['rms_accel_v'], ratio * start['rms_accel_omega'])
                floor = comfort_floor(trajectory, platform, DT_S, SEEDS, *budget)
                print(f'{text:>8} {label:>22} {tuned["mse_x"]:9.3e} '
                      f'{tuned["mse_x"] / white.mse_x:7.2f} {tuned["mse_x"] / floor.mse_x:9.2f} '
                      f'{tuned["mse_y"]:9.3e} {tuned["mse_y"] / white.mse_y:7.2f} '
                      f'{tuned["mse_y"] / floor.mse_y:9.2f} '
                      f'{floor.mse_x:10.3e}, {floor.mse_y:9.3e} '
                      f'{tuned["rms_accel_v"]:9.3f}, {tuned["rms_accel_omega"]:8.3f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
