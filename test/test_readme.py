"""The README stays true: its parameter tables are the specs, its commands exist."""

from __future__ import annotations

from pathlib import Path

from wheelchair_control.cli import param_docs

ROOT = Path(__file__).resolve().parent.parent


def test_parameter_tables_match_the_specs():
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    assert param_docs.updated(text) == text, (
        'README parameter tables are stale: run '
        '`.venv/bin/python -m wheelchair_control.cli.param_docs README.md`')


def test_quick_start_commands_are_make_targets():
    readme = (ROOT / 'README.md').read_text(encoding='utf-8')
    makefile = (ROOT / 'Makefile').read_text(encoding='utf-8')
    for target in ('demo', 'test'):
        assert f'make {target}' in readme
        assert f'\n{target}:' in makefile
    assert 'make test' in (ROOT / '.ci' / 'run').read_text(encoding='utf-8')
