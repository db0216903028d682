"""
Reports of a run: the paper's metrics over the run and per segment, CSV, PNG plots, JSON.

A *segment* is a stretch where the reference keeps one kind of motion: ``stop``, ``line``
(omega_R = 0), ``arc`` or ``reverse``, as in the paper's line and circle.  Plots follow the
paper's Figures 8-10 (path of G against the reference, errors over time) and add the adaptive
parameters and the commands (with the recorded ``accel_cmd`` when there is one).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from wheelchair_control.core.metrics import tracking_metrics, TrackingMetrics
from wheelchair_control.core.simulate import COLUMN, SERIES_COLUMNS
from wheelchair_control.offline.errors import OutputExistsError

#: |v_R| [m/s] and |omega_R| [rad/s] under which the reference counts as still / straight.
STILL_MPS = 1e-3
STRAIGHT_RADPS = 1e-3

#: Files a report directory holds.
REPORT_FILES = ('series.csv', 'summary.json', 'path.png', 'errors.png', 'adaptation.png',
                'commands.png')


def metrics_of(series: np.ndarray) -> TrackingMetrics:
    """Return the core metrics of rows in :data:`SERIES_COLUMNS` layout."""
    c = COLUMN
    return tracking_metrics(series[:, c['t']],
                            series[:, [c['ref_x'], c['ref_y'], c['ref_theta']]],
                            series[:, [c['x_g'], c['y_g'], c['theta']]],
                            series[:, [c['v_dot'], c['omega_dot']]])


def segment_kinds(v_ref: np.ndarray, omega_ref: np.ndarray) -> np.ndarray:
    """Return the kind of motion of each reference sample (``stop/line/arc/reverse``)."""
    kinds = np.where(np.abs(omega_ref) < STRAIGHT_RADPS, 'line', 'arc').astype(object)
    kinds[v_ref < -STILL_MPS] = 'reverse'
    kinds[(np.abs(v_ref) < STILL_MPS) & (np.abs(omega_ref) < STRAIGHT_RADPS)] = 'stop'
    return kinds


def segments(series: np.ndarray) -> list[tuple[str, int, int]]:
    """Return ``(kind, first_row, end_row)`` of each stretch of one kind of motion."""
    kinds = segment_kinds(series[:, COLUMN['ref_v']], series[:, COLUMN['ref_omega']])
    out = []
    start = 0
    for i in range(1, len(kinds) + 1):
        if i == len(kinds) or kinds[i] != kinds[start]:
            out.append((str(kinds[start]), start, i))
            start = i
    return out


def summarise(series: np.ndarray) -> dict[str, Any]:
    """Return the run's metrics and each segment's, JSON-friendly."""
    out: dict[str, Any] = {'run': metrics_of(series).as_dict(), 'segments': []}
    t = series[:, COLUMN['t']]
    for kind, lo, hi in segments(series):
        seg = metrics_of(series[lo:hi]).as_dict()
        seg.update(kind=kind, t_start_s=float(t[lo]), t_end_s=float(t[hi - 1]))
        out['segments'].append(seg)
    return out


def format_table(summary: Mapping[str, Any]) -> str:
    """Return the run and segment metrics as a plain-text table."""
    head = (f'{"part":<14}{"t [s]":>14}{"MSE_x":>11}{"MSE_y":>11}{"MSE_th":>11}'
            f'{"max lat":>10}{"rms acc v":>10}{"rms jerk v":>11}')
    lines = [head, '-' * len(head)]

    def line(name: str, m: Mapping[str, Any], span: str) -> str:
        return (f'{name:<14}{span:>14}{m["mse_x"]:>11.3e}{m["mse_y"]:>11.3e}'
                f'{m["mse_theta"]:>11.3e}{m["max_lateral_error"]:>10.4f}'
                f'{m["rms_accel"][0]:>10.4f}{m["rms_jerk"][0]:>11.3f}')

    run = summary['run']
    lines.append(line('run', run, f'{run["samples"]} samples'))
    for i, seg in enumerate(summary['segments']):
        lines.append(line(f'{i + 1}: {seg["kind"]}', seg,
                          f'{seg["t_start_s"]:.1f}-{seg["t_end_s"]:.1f}'))
    return '\n'.join(lines)


def check_outputs(paths: Sequence[str | Path], force: bool) -> None:
    """Raise :class:`OutputExistsError` if any output exists and ``force`` is not set."""
    for path in paths:
        if Path(path).exists() and not force:
            raise OutputExistsError(f'{str(path)!r} exists; pass --force to overwrite it')


def write_csv(path: str | Path, series: np.ndarray, stamp_s: np.ndarray,
              recorded_accel: np.ndarray | None = None) -> None:
    """Write the time series with a header row (SI units; ``stamp`` absolute [s])."""
    header = ['stamp'] + list(SERIES_COLUMNS)
    table = np.column_stack([stamp_s, series])
    if recorded_accel is not None:
        header += ['recorded_v_dot', 'recorded_omega_dot']
        table = np.column_stack([table, recorded_accel])
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows([repr(float(v)) for v in row] for row in table)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def write_json(path: str | Path, document: Mapping[str, Any]) -> None:
    """Write ``document`` as JSON (NaN and inf as null)."""
    Path(path).write_text(json.dumps(_json_safe(dict(document)), indent=2) + '\n',
                          encoding='utf-8')


def write_plots(directory: str | Path, series: np.ndarray,
                recorded_accel: np.ndarray | None = None, title: str = '') -> list[Path]:
    """Write the four PNG figures of :data:`REPORT_FILES` into ``directory``; return them."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    directory = Path(directory)
    c = COLUMN
    t = series[:, c['t']]
    written = []

    def save(fig: Any, name: str) -> None:
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        path = directory / name
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(series[:, c['ref_x']], series[:, c['ref_y']], 'k--', label='reference G')
    ax.plot(series[:, c['x_g']], series[:, c['y_g']], 'b-', label='platform G')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.axis('equal')
    ax.legend()
    save(fig, 'path.png')

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    dx = series[:, c['ref_x']] - series[:, c['x_g']]
    dy = series[:, c['ref_y']] - series[:, c['y_g']]
    dth = (series[:, c['ref_theta']] - series[:, c['theta']] + np.pi) % (2 * np.pi) - np.pi
    for ax, values, label in zip(axes, (dx, dy, dth),
                                 ('x error [m]', 'y error [m]', 'heading error [rad]')):
        ax.plot(t, values)
        ax.set_ylabel(label)
        ax.grid(True)
    axes[-1].set_xlabel('t [s]')
    save(fig, 'errors.png')

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for name in ('theta_v1', 'theta_v2'):
        axes[0].plot(t, series[:, c[name]], label=name)
    for name in ('theta_w1', 'theta_w2'):
        axes[1].plot(t, series[:, c[name]], label=name)
    axes[0].set_ylabel('linear axis')
    axes[1].set_ylabel('angular axis')
    axes[1].set_xlabel('t [s]')
    for ax in axes:
        ax.legend()
        ax.grid(True)
    save(fig, 'adaptation.png')

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, name, label, k in ((axes[0], 'v_dot', 'v_dot [m/s^2]', 0),
                               (axes[1], 'omega_dot', 'omega_dot [rad/s^2]', 1)):
        ax.plot(t, series[:, c[name]], label='replayed')
        if recorded_accel is not None:
            ax.plot(t, recorded_accel[:, k], '--', label='recorded')
            ax.legend()
        ax.set_ylabel(label)
        ax.grid(True)
    axes[1].set_xlabel('t [s]')
    save(fig, 'commands.png')
    return written


def write_report(directory: str | Path, series: np.ndarray, stamp_s: np.ndarray,
                 document: Mapping[str, Any], recorded_accel: np.ndarray | None = None,
                 force: bool = False, title: str = '') -> list[Path]:
    """Write CSV, JSON and plots into ``directory`` (created); refuse to overwrite."""
    directory = Path(directory)
    check_outputs([directory / name for name in REPORT_FILES], force)
    directory.mkdir(parents=True, exist_ok=True)
    write_csv(directory / 'series.csv', series, stamp_s, recorded_accel)
    write_json(directory / 'summary.json', document)
    return [directory / 'series.csv', directory / 'summary.json'] + \
        write_plots(directory, series, recorded_accel, title)
