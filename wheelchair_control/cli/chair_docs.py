"""
README's chair figures, produced from the shipped chair files.

``python -m wheelchair_control.cli.chair_docs README.md`` rewrites the block between
``<!-- chair:start -->`` and ``<!-- chair:end -->``: what ``config/controller_chair.yaml``
holds (read from the file), and ITC's figures on every chair scenario run with the shipped
files as they are (:data:`SEEDS` seeds).  A test regenerates the block and fails when the
README and the files disagree.
"""

from __future__ import annotations

from pathlib import Path
import sys
from typing import Any, Mapping

import numpy as np

from wheelchair_control.core.config_files import config_path
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.runner import run_once
from wheelchair_control.core.scenarios import resolve_scenario, SCENARIOS

START = '<!-- chair:start -->'
END = '<!-- chair:end -->'
#: Seeds of the figures.
SEEDS = (0, 1, 2)


def _g(x: float) -> str:
    return f'{x:.2g}' if abs(x) >= 1e-3 or x == 0.0 else f'{x:.1e}'


def describe_controller(values: Mapping[str, Any]) -> str:
    """Return a sentence of what a resolved ``controller`` map holds for ITC on the chair."""
    theta = values['itc.theta_init']
    lam_v, lam_w = values['mrac.linear.lambda'], values['mrac.angular.lambda']
    if theta[0] == 1.0 and theta[2] == 1.0 and theta[1] == lam_v and theta[3] == lam_w:
        theta_text = (f'θ(0) = ({_g(theta[0])}, {_g(theta[1])}, {_g(theta[2])}, '
                      f'{_g(theta[3])}), that is (1, λ) on both axes: velocity feedback from '
                      'the first step')
    elif theta[1] == 0.0 and theta[3] == 0.0:
        theta_text = (f"θ(0) = ({_g(theta[0])}, 0, {_g(theta[2])}, 0), the paper's "
                      'simulation values: no velocity feedback until θ2 has adapted')
    else:
        theta_text = 'θ(0) = (' + ', '.join(_g(t) for t in theta) + ')'
    estimator = (f'the online bias estimator on (γ_b = {_g(values["bias_estimator.gamma_v"])}, '
                 f'{_g(values["bias_estimator.gamma_omega"])})'
                 if values['bias_estimator.enabled'] else 'no online bias estimator')
    tau_v, tau_w = values['mrac.linear.drive_tau_s'], values['mrac.angular.drive_tau_s']
    lead_v, lead_w = values['feedforward.linear.lead_s'], values['feedforward.angular.lead_s']
    drive = (f'the drive-lag model in the velocity feedback ({_g(tau_v)} s, {_g(tau_w)} s)'
             if tau_v > 0.0 or tau_w > 0.0 else 'no drive-lag model')
    lead = (f'feed-forward lead {_g(lead_v)} s, {_g(lead_w)} s'
            if lead_v > 0.0 or lead_w > 0.0 else 'no feed-forward lead')
    return (
        f'`config/controller_chair.yaml` as shipped: `{values["controller_type"]}`, '
        f'K_x = {_g(values["itc.k_x"])}, K_y = {_g(values["itc.k_y"])}; {theta_text}; '
        f'λ = {_g(lam_v)}, {_g(lam_w)}, γ = {_g(values["mrac.linear.gamma"])}, '
        f'{_g(values["mrac.angular.gamma"])}; MRAC mode `{values["mrac.mode"]}`, {drive}; '
        f'{lead}; bias means '
        f'v_b = {_g(values["bias.v_b_mps"])} m/s, ω_b = {_g(values["bias.omega_b_radps"])} '
        f'rad/s with {estimator}; acceleration limits '
        f'{_g(values["limits.linear.max_acceleration"])} m/s² up, '
        f'{_g(values["limits.linear.max_deceleration"])} m/s² down, '
        f'{_g(values["limits.angular.max_acceleration"])} rad/s²; velocities '
        f'{_g(values["limits.linear.min_velocity"])} to '
        f'{_g(values["limits.linear.max_velocity"])} m/s, ±'
        f'{_g(values["limits.angular.max_velocity"])} rad/s.')


def chair_figures() -> list[dict[str, Any]]:
    """Return ITC's mean figures over :data:`SEEDS` on every chair scenario, shipped files."""
    rows = []
    for scenario in SCENARIOS.values():
        if not scenario.for_chair:
            continue
        params = resolve_scenario(scenario)
        runs = [run_once(params, 'itc', seed).metrics for seed in SEEDS]
        rows.append({
            'scenario': scenario.name, 'plant': scenario.plant,
            'mse_x': float(np.mean([m.mse_x for m in runs])),
            'mse_y': float(np.mean([m.mse_y for m in runs])),
            'mse_theta': float(np.mean([m.mse_theta for m in runs])),
            'max_lateral_error': float(np.max([m.max_lateral_error for m in runs])),
            'rms_accel_v': float(np.mean([m.rms_accel[0] for m in runs])),
            'paper': dict(scenario.paper.get('itc', {})),
        })
    return rows


def render() -> str:
    """Return the README block (without the markers)."""
    values = CONTROLLER.resolve(params_for_node([config_path('controller_chair.yaml')],
                                                'controller'))
    lines = [describe_controller(values), '',
             f'ITC with the shipped chair files (`wheelchair-sim --scenario NAME --controllers '
             f'itc --seeds {len(SEEDS)}`; means over seeds {SEEDS[0]}-{SEEDS[-1]}, max lateral '
             "error: the worst seed; the paper's figures are its experiments on the real chair, "
             'for orientation only):', '',
             '| scenario | plant | MSE_x [m²] | MSE_y [m²] | MSE_θ [rad²] | max lateral [m] '
             '| RMS v̇ [m/s²] | paper ITC MSE_x / MSE_y |',
             '|---|---|---|---|---|---|---|---|']
    for row in chair_figures():
        paper = row['paper']
        paper_text = (f'{paper["mse_x"]:.3g} / {paper["mse_y"]:.3g}' if paper else '-')
        lines.append(f'| `{row["scenario"]}` | `{row["plant"]}` | {row["mse_x"]:.2e} | '
                     f'{row["mse_y"]:.2e} | {row["mse_theta"]:.2e} | '
                     f'{row["max_lateral_error"]:.3f} | {row["rms_accel_v"]:.3f} | '
                     f'{paper_text} |')
    return '\n'.join(lines)


def updated(text: str) -> str:
    """Return ``text`` with the block between the markers regenerated."""
    start, end = text.find(START), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f'markers {START} ... {END} not found')
    return text[:start + len(START)] + '\n' + render() + '\n' + text[end:]


def main(argv: list[str] | None = None) -> int:
    """Rewrite the chair block of the given README file."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print('usage: python -m wheelchair_control.cli.chair_docs README.md', file=sys.stderr)
        return 2
    path = Path(args[0])
    try:
        text = path.read_text(encoding='utf-8')
        new = updated(text)
    except (OSError, ValueError) as err:
        print(f'chair_docs: error: {err}', file=sys.stderr)
        return 2
    if new != text:
        path.write_text(new, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
