"""Where the tests find the package's executables: colcon's install tree, a venv, ``PATH``."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest
from test_node_support import executable_dirs, find_executable, PACKAGE


def _install(prefix: Path, name: str, *, in_index: bool) -> Path:
    """Put an executable ``name`` in ``prefix/lib/wheelchair_control`` as colcon does."""
    lib = prefix / 'lib' / PACKAGE
    lib.mkdir(parents=True)
    exe = lib / name
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    if in_index:
        index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
        index.mkdir(parents=True)
        (index / PACKAGE).write_text('')
    return exe


def test_the_ament_index_prefix_comes_first(tmp_path, monkeypatch):
    exe = _install(tmp_path / 'install', 'wc-lookup-probe', in_index=True)
    on_path = _install(tmp_path / 'elsewhere', 'wc-lookup-probe', in_index=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'install'))
    monkeypatch.setenv('PATH', str(on_path.parent))
    assert executable_dirs()[0] == exe.parent
    assert find_executable('wc-lookup-probe') == exe


def test_without_the_index_path_is_searched_after_the_interpreter_dir(tmp_path, monkeypatch):
    on_path = _install(tmp_path / 'elsewhere', 'wc-lookup-probe', in_index=False)
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    monkeypatch.setenv('PATH', str(on_path.parent))
    assert executable_dirs()[0] == Path(sys.executable).parent
    assert find_executable('wc-lookup-probe') == on_path


def test_a_missing_executable_is_named(monkeypatch):
    monkeypatch.setenv('PATH', '')
    with pytest.raises(FileNotFoundError, match='wc-no-such-executable'):
        find_executable('wc-no-such-executable')


def test_the_installed_controller_is_found_and_runs():
    exe = find_executable('controller')
    print(f'controller executable: {exe}')  # test_colcon_build reads this from the junit XML
    proc = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert 'itc.k_x' in proc.stdout
