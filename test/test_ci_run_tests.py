"""
``.ci/run_tests.py`` (``make test``) on a fake suite: only failed realtime tests run again.

Each case writes a tiny test directory into ``tmp_path`` and runs the script on it in a
subprocess; a test that fails once then passes counts its runs in a file.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import textwrap

SCRIPT = Path(__file__).resolve().parents[1] / '.ci' / 'run_tests.py'

CONFTEST = """
def pytest_configure(config):
    config.addinivalue_line('markers', 'realtime: depends on timing')
"""

HEADER = '''
from pathlib import Path

import pytest

COUNTS = Path(__file__).parent / 'counts'


def runs(name):
    """Count one more run of ``name``; return how many there were."""
    path = COUNTS / name
    path.parent.mkdir(exist_ok=True)
    n = int(path.read_text()) + 1 if path.exists() else 1
    path.write_text(str(n))
    return n
'''

FLAKY = """
@pytest.mark.realtime
def test_flaky():
    assert runs('flaky') > 1
"""

ALWAYS_FAILS_REALTIME = """
@pytest.mark.realtime
def test_always_late():
    runs('late')
    assert False, 'late again'
"""

ALWAYS_FAILS = """
def test_wrong():
    runs('wrong')
    assert 1 + 1 == 3
"""

PASSES = """
def test_right():
    runs('right')


@pytest.mark.parametrize('n', [1, 2])
def test_skipped(n):
    pytest.skip('not here')
"""


def run_script(tmp_path: Path, *parts: str) -> tuple[subprocess.CompletedProcess, Path]:
    (tmp_path / 'pytest.ini').write_text('[pytest]\n')
    (tmp_path / 'conftest.py').write_text(CONFTEST)
    (tmp_path / 'test_fake.py').write_text(HEADER + ''.join(parts))
    proc = subprocess.run([sys.executable, str(SCRIPT), '-rfE'],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    return proc, tmp_path / 'counts'


def count(counts: Path, name: str) -> int:
    path = counts / name
    return int(path.read_text()) if path.exists() else 0


def last_line(proc: subprocess.CompletedProcess) -> str:
    return proc.stdout.strip().splitlines()[-1]


def test_a_realtime_flake_is_run_again_named_and_passes(tmp_path):
    proc, counts = run_script(tmp_path, FLAKY, PASSES)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (count(counts, 'flaky'), count(counts, 'right')) == (2, 1)
    assert 'FLAKE (passed on rerun): test_fake.py::test_flaky' in proc.stdout
    assert 'FAILED' not in proc.stdout.split('every test that failed')[-1]
    assert last_line(proc).strip('= ').startswith('2 passed, 2 skipped in ')


def test_a_realtime_test_failing_twice_fails_the_run(tmp_path):
    proc, counts = run_script(tmp_path, FLAKY, ALWAYS_FAILS_REALTIME, PASSES)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert (count(counts, 'flaky'), count(counts, 'late'), count(counts, 'right')) == (2, 2, 1)
    assert 'FLAKE (passed on rerun): test_fake.py::test_flaky' in proc.stdout
    assert 'FAILED (failed again on rerun): test_fake.py::test_always_late' in proc.stdout
    assert last_line(proc).strip('= ').startswith('1 failed, 2 passed, 2 skipped in ')


def test_a_failure_of_a_test_not_marked_realtime_is_never_run_again(tmp_path):
    proc, counts = run_script(tmp_path, FLAKY, ALWAYS_FAILS, PASSES)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert (count(counts, 'flaky'), count(counts, 'wrong'), count(counts, 'right')) == (1, 1, 1)
    assert 'FAILED (not realtime): test_fake.py::test_wrong' in proc.stdout
    assert 'FAILED (realtime, not rerun): test_fake.py::test_flaky' in proc.stdout
    assert last_line(proc).strip('= ').startswith('2 failed, 1 passed, 2 skipped in ')


def test_a_passing_suite_ends_with_pytests_own_summary(tmp_path):
    proc, counts = run_script(tmp_path, PASSES)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert count(counts, 'right') == 1
    assert 'make test' not in proc.stdout
    assert last_line(proc).startswith('1 passed, 2 skipped in ')


def test_a_collection_error_fails_without_a_rerun(tmp_path):
    proc, counts = run_script(tmp_path, FLAKY, textwrap.dedent("""
        import no_such_module_here
    """))
    assert proc.returncode != 0
    assert 'no rerun' in proc.stdout
    assert count(counts, 'flaky') == 0
