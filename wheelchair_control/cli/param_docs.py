"""
Render the parameter specs as Markdown tables, for the README.

``python -m wheelchair_control.cli.param_docs README.md`` rewrites the block between
``<!-- params:start -->`` and ``<!-- params:end -->``; a test checks that the README is current.
"""

from __future__ import annotations

import importlib
from pathlib import Path
import sys

from wheelchair_control.core.params import NodeSpec

START = '<!-- params:start -->'
END = '<!-- params:end -->'

#: Where each node's spec lives, in README order.
SPEC_LOCATIONS = (
    ('wheelchair_control.core.param_specs', 'CONTROLLER'),
    ('wheelchair_control.core.param_specs', 'TRAJECTORY_PUBLISHER'),
    ('wheelchair_control.core.param_specs', 'SIM_PLATFORM'),
    ('wheelchair_control.can.bridge_params', 'CAN_BRIDGE'),
)


def all_specs() -> list[NodeSpec]:
    """Return every node's spec that can be imported."""
    specs = []
    for module, name in SPEC_LOCATIONS:
        try:
            specs.append(getattr(importlib.import_module(module), name))
        except (ImportError, AttributeError):
            continue
    return specs


def _value(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return '[' + ', '.join(_value(v) for v in value) + ']'
    return str(value)


def render() -> str:
    """Return the Markdown tables of every spec."""
    out = []
    for spec in all_specs():
        out.append(f'#### `{spec.node_name}`\n')
        out.append('| parameter | type | default | units | range | description |')
        out.append('|---|---|---|---|---|---|')
        for p in spec.params:
            if p.choices:
                rng = ' / '.join(p.choices)
            elif p.min_value is not None or p.max_value is not None:
                rng = f'[{_value(p.min_value)}, {_value(p.max_value)}]'
            else:
                rng = ''
            ro = ' (read-only)' if p.read_only else ''
            out.append(f'| `{p.name}` | {p.type} | `{_value(p.default)}` | {p.units} | {rng} | '
                       f'{p.description}{ro} |')
        out.append('')
    return '\n'.join(out)


def updated(text: str) -> str:
    """Return ``text`` with the parameter block replaced by the current tables."""
    head, sep, rest = text.partition(START)
    if not sep or END not in rest:
        raise ValueError(f'no {START} ... {END} block')
    _, _, tail = rest.partition(END)
    return f'{head}{START}\n{render()}\n{END}{tail}'


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0] if args else 'README.md')
    path.write_text(updated(path.read_text(encoding='utf-8')), encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
