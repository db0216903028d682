"""
Why the shipped chair file holds what it holds: the robustness matrix with one value changed.

    PYTHONPATH=. python bench/matrix_ablation.py [--seeds N] [--jobs 2]

Each variant is ``config/controller_chair.yaml`` with one change (a params file of a
``controller`` section read over it); prints, per variant, the cells that meet the aim and the
cells that miss with their figures.  README's "The chair file and the robustness matrix" quotes
this run.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile

from wheelchair_control.core.params import write_params_file
from wheelchair_control.offline.matrix import format_table, ParamsSet, run_matrix, summary

VARIANTS = {
    'shipped': {},
    'mode-paper': {'mrac.mode': 'paper'},
    'theta0-paper': {'itc.theta_init': [1.0, 0.0, 1.0, 0.0]},
    'table2-gains': {'itc.k_x': 0.5, 'itc.k_y': 0.5},
    'k_x-0.5': {'itc.k_x': 0.5},
    'k_y-0.5': {'itc.k_y': 0.5},
    'k_y-3': {'itc.k_y': 3.0},
    'no-estimator': {'bias_estimator.enabled': False},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--jobs', type=int, default=2, choices=(1, 2))
    parser.add_argument('--variants', default=','.join(VARIANTS))
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        sets = []
        for name in args.variants.split(','):
            path = Path(tmp) / f'{name}.yaml'
            write_params_file(path, {'controller': VARIANTS[name]})
            sets.append(ParamsSet(name, (str(path),)))
        cells = run_matrix(sets, seeds=range(args.seeds), jobs=args.jobs)
    for label, s in summary(cells).items():
        print(f'{label}: {s["meet_aim"]}/{s["cells"]} meet; worst MSE_x {s["worst_mse_x"]:.2e} '
              f'MSE_y {s["worst_mse_y"]:.2e}; diverged {s["diverged"]}, outside limits '
              f'{s["outside_limits"]}')
    print(format_table([c for c in cells if not c.meets_aim]).split('\n')[0])
    for line in format_table([c for c in cells if not c.meets_aim]).split('\n')[1:]:
        if not line.split(':')[0] in VARIANTS:
            print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
