"""
The fault campaign's outputs: the JSON, the table in RELIABILITY.md, the speed plot, bag checks.

No ROS in here; the campaign (:mod:`wheelchair_control.faults`) hands over plain
dicts and arrays.
"""

from __future__ import annotations

import json
from pathlib import Path
import re
from typing import Any, Mapping, Sequence

import numpy as np

#: Markers between which ``RELIABILITY.md`` holds the generated part.
BEGIN_MARK = '<!-- wheelchair-faults: begin -->'
END_MARK = '<!-- wheelchair-faults: end -->'
#: Markers of the process deployment's part (``--deployment processes``).
DEPLOYMENT_MARKS = ('<!-- wheelchair-faults processes: begin -->',
                    '<!-- wheelchair-faults processes: end -->')
#: Seconds of speed shown before and after each injection in the plot.
PLOT_BEFORE_S = 1.0
PLOT_AFTER_S = 4.0


def check_bag(path: Path, expected_counts: Mapping[str, int] | None = None
              ) -> tuple[bool, dict[str, int], list[str]]:
    """
    Check that a recorded bag opens and its message counts are consistent.

    The count of each topic in the bag's metadata must equal the messages read from it, and,
    when given, what the recorder wrote (``expected_counts``: topic -> messages).  Returns
    ``(intact, counts read, problems)``.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    problems: list[str] = []
    counts: dict[str, int] = {}
    try:
        with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            declared: dict[str, int] = {}
            for conn in reader.connections:
                declared[conn.topic] = declared.get(conn.topic, 0) + conn.msgcount
            last_ns = None
            for conn, timestamp, _raw in reader.messages():
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
                if last_ns is not None and timestamp < last_ns:
                    problems.append('messages not in time order')
                    last_ns = None
                last_ns = timestamp
    except Exception as err:  # noqa: B902 - any failure to read is "not intact"
        return False, counts, [f'cannot read {path}: {type(err).__name__}: {err}']
    for topic, n in declared.items():
        if counts.get(topic, 0) != n:
            problems.append(f'{topic}: metadata says {n}, read {counts.get(topic, 0)}')
    for topic, n in (expected_counts or {}).items():
        if counts.get(topic, 0) != n:
            problems.append(f'{topic}: recorder wrote {n}, read {counts.get(topic, 0)}')
    return not problems, counts, problems


def write_json(path: Path, classes: Mapping[str, Mapping[str, Any]],
               meta: Mapping[str, Any]) -> None:
    """Write ``{"classes": {...}, "meta": {...}}``."""
    Path(path).write_text(json.dumps({'classes': dict(classes), 'meta': dict(meta)}, indent=2)
                          + '\n', encoding='utf-8')


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    return str(value)


def markdown_table(classes: Mapping[str, Mapping[str, Any]],
                   descriptions: Mapping[str, str] | None = None) -> str:
    """Return the per-class table (Markdown)."""
    head = ('| class | expect | n | runaways | unrequested resumes | max stop distance [m] | '
            'd_max [m] | detection bound | max detection [s] | max time to standstill [s] | '
            'ride-throughs | bags | passed |')
    lines = [head, '|' + '---|' * (head.count('|') - 1)]
    for name, c in classes.items():
        if 'error' in c:
            lines.append(f"| `{name}` | harness error: {c['error']} |" + ' |' * 11
                         + ' **FAIL** |')
            continue
        bound = c.get('bound', {})
        lines.append('| ' + ' | '.join([
            f'`{name}`', c.get('expect', '-'), _fmt(c['injections']), _fmt(c['runaways']),
            _fmt(c['unrequested_resumes']), _fmt(c['max_stop_distance_m']), _fmt(c['d_max_m']),
            f"{bound.get('detect_bound', '-')} {_fmt(bound.get('detect_bound_s'), 2)} s",
            _fmt(c.get('max_detection_s')), _fmt(c['max_time_to_standstill_s']),
            _fmt(c.get('ride_throughs')),
            {True: 'intact', None: 'none'}.get(c.get('bags_intact', True), 'BROKEN'),
            '**pass**' if c['passed'] else '**FAIL**']) + ' |')
    out = '\n'.join(lines) + '\n'
    if descriptions:
        out += '\n' + '\n'.join(f'- `{k}`: {v}' for k, v in descriptions.items()
                                if k in classes) + '\n'
    return out


def failure_notes(classes: Mapping[str, Mapping[str, Any]]) -> str:
    """Return, per failed class, the notes of its failed injections (Markdown list)."""
    lines = []
    for name, c in classes.items():
        if c['passed']:
            continue
        notes: dict[str, int] = {}
        for r in c.get('per_injection', []):
            if not r['passed'] or not r.get('bag_intact', True):
                for note in r['notes'] or ['failed']:
                    key = re.sub(r'\d+(\.\d+)?', '#', note.split(' (')[0])
                    notes[key] = notes.get(key, 0) + 1
        summary = '; '.join(f'{k} ({n}x)' for k, n in notes.items())
        lines.append(f'- `{name}`: {summary}')
    return '\n'.join(lines) + ('\n' if lines else '')


def plot_speed(path: Path, windows: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
               title: str = 'Chair speed around the injections') -> None:
    """
    Plot the speed around each injection, one panel per class.

    ``windows``: class -> list of ``(t - t_inject [s], speed [m/s])`` arrays.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(windows)
    cols = 4
    rows = max(1, (len(names) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 2.6 * rows), squeeze=False,
                             sharex=True)
    for ax, name in zip(axes.flat, names):
        for t, s in windows[name]:
            ax.plot(t, s, linewidth=0.8)
        ax.axvline(0.0, color='k', linewidth=0.6, linestyle='--')
        ax.set_title(name, fontsize=9)
        ax.set_xlim(-PLOT_BEFORE_S, PLOT_AFTER_S)
        ax.grid(True, linewidth=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel('t - t_inject [s]')
    for ax in axes[:, 0]:
        ax.set_ylabel('speed [m/s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def update_reliability(path: Path, generated: str,
                       marks: tuple[str, str] = (BEGIN_MARK, END_MARK)) -> None:
    """Put ``generated`` between the markers of ``path`` (append them when absent)."""
    path = Path(path)
    begin, end = marks
    text = path.read_text(encoding='utf-8') if path.exists() else '# Reliability\n'
    block = f'{begin}\n{generated.rstrip()}\n{end}'
    if begin in text and end in text:
        before = text.split(begin)[0]
        after = text.split(end, 1)[1]
        text = before + block + after
    else:
        text = text.rstrip() + '\n\n' + block + '\n'
    path.write_text(text, encoding='utf-8')
