"""
``make test``: the suite once; a failed ``realtime`` test once more; flakes named at the end.

::

    python .ci/run_tests.py [PYTEST_ARGS ...]

runs ``python -m pytest PYTEST_ARGS`` in the current directory.  If every test passed, that is
all (pytest's own summary line is the last line).  Otherwise:

- a failure (or error) of a test *not* marked ``realtime``, a collection error, an interrupted
  run or a pytest usage/internal error fails at once, with no rerun: those do not depend on luck;
- else the failed tests, all marked ``realtime`` (they depend on wall-clock, DDS or CAN bus
  timing on a shared machine), are run once more on their own, in one pytest process.

A closing summary then lists every test that failed in the full run: ``FLAKE (passed on
rerun)``, ``FAILED (failed again on rerun)``, ``FAILED (realtime, not rerun)`` or ``FAILED (not
realtime)``; its last line has pytest's summary format (``N failed, N passed, ... in S``: each
test counted by its outcome after its rerun, the wall time of both runs).  The exit status is 0
only if nothing failed for good.

This file is also the pytest plugin that tells the script which tests failed and which are
marked ``realtime`` (``-p run_tests`` with this directory on ``PYTHONPATH``; it only records
when :data:`REPORT_ENV` names a file).
"""

from __future__ import annotations

from collections import Counter
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any, Iterable

#: The environment variable that names the plugin's report file (JSON lines).
REPORT_ENV = 'WHEELCHAIR_TEST_REPORT'
#: The marker of the tests that may be run once more.
MARKER = 'realtime'
#: Options of both pytest runs.
BASE_ARGS = ('-q', '-o', 'cache_dir=.pytest_cache')
#: pytest's exit status of a run in which some tests failed (the only one a rerun can mend).
TESTS_FAILED = 1
#: Outcome categories that fail a run, and pytest's order of the summary line.
FAILING = ('failed', 'error')
ORDER = ('failed', 'passed', 'skipped', 'deselected', 'xfailed', 'xpassed', 'error')


# -- the plugin (loaded inside each pytest run)

class _Recorder:
    """Writes what the script needs to the report file, one JSON object a line."""

    def __init__(self, config: Any, path: Path) -> None:
        self._config = config
        self._stream = open(path, 'a', encoding='utf-8')

    def _write(self, **record: Any) -> None:
        self._stream.write(json.dumps(record) + '\n')
        self._stream.flush()

    def pytest_collection_finish(self, session: Any) -> None:
        self._write(event='collected', realtime=[
            item.nodeid for item in session.items if item.get_closest_marker(MARKER)])

    def pytest_deselected(self, items: list[Any]) -> None:
        self._write(event='deselected', count=len(items))

    def pytest_collectreport(self, report: Any) -> None:
        if report.failed:
            self._write(event='outcome', nodeid=report.nodeid or '<collection>',
                        category='error', when='collect')

    def pytest_runtest_logreport(self, report: Any) -> None:
        category = self._config.hook.pytest_report_teststatus(
            report=report, config=self._config)[0]
        if category and getattr(report, 'count_towards_summary', True):
            self._write(event='outcome', nodeid=report.nodeid, category=category,
                        when=report.when)

    def pytest_sessionfinish(self, session: Any, exitstatus: int) -> None:
        self._write(event='finished', exitstatus=int(exitstatus))
        self._stream.close()


def pytest_configure(config: Any) -> None:
    """Register the recorder when the script asked for a report (see :data:`REPORT_ENV`)."""
    path = os.environ.get(REPORT_ENV)
    if path:
        config.pluginmanager.register(_Recorder(config, Path(path)), 'run-tests-recorder')


# -- the script

class Run:
    """What one pytest run reported: outcome categories per test, the realtime tests."""

    def __init__(self, lines: Iterable[str], returncode: int, duration_s: float) -> None:
        self.returncode = returncode
        self.duration_s = duration_s
        self.realtime: set[str] = set()
        self.outcomes: dict[str, list[str]] = {}
        self.deselected = 0
        self.exitstatus: int | None = None
        for line in lines:
            record = json.loads(line)
            if record['event'] == 'collected':
                self.realtime.update(record['realtime'])
            elif record['event'] == 'outcome':
                self.outcomes.setdefault(record['nodeid'], []).append(record['category'])
            elif record['event'] == 'deselected':
                self.deselected += record['count']
            elif record['event'] == 'finished':
                self.exitstatus = record['exitstatus']

    @property
    def finished(self) -> bool:
        """Whether pytest ended its session normally (it was not killed)."""
        return self.exitstatus is not None

    def failed(self) -> list[str]:
        """Return the tests with a failing outcome (call, set-up, tear-down, collection)."""
        return [nodeid for nodeid, categories in self.outcomes.items()
                if any(c in FAILING for c in categories)]


def run_pytest(args: list[str]) -> Run:
    """Run ``python -m pytest args`` with the recorder; return what it reported."""
    here = str(Path(__file__).resolve().parent)
    with tempfile.TemporaryDirectory(prefix='run-tests-') as tmp:
        report = Path(tmp) / 'report.jsonl'
        report.touch()
        env = dict(os.environ)
        env[REPORT_ENV] = str(report)
        env['PYTHONPATH'] = os.pathsep.join(p for p in (here, env.get('PYTHONPATH')) if p)
        sys.stdout.flush()
        start = time.monotonic()
        proc = subprocess.run([sys.executable, '-m', 'pytest', '-p', 'run_tests', *args],
                              env=env)
        return Run(report.read_text(encoding='utf-8').splitlines(), proc.returncode,
                   time.monotonic() - start)


def summary_line(counts: Counter, duration_s: float) -> str:
    """Return pytest's closing line (as with ``-q``) for ``counts`` by category."""
    parts = [f'{counts[c]} {c if c != "error" or counts[c] == 1 else "errors"}'
             for c in ORDER if counts[c]]
    parts += [f'{n} {c}' for c, n in sorted(counts.items()) if c not in ORDER and n]
    text = ', '.join(parts) or 'no tests ran'
    text += f' in {duration_s:.2f}s'
    if duration_s >= 60:
        seconds = int(duration_s)
        text += f' ({seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d})'
    return text


def main(argv: list[str] | None = None) -> int:
    """Run the suite, rerun the failed realtime tests once; return the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    first = run_pytest([*BASE_ARGS, *args])
    if first.returncode == 0:
        return 0
    failed = first.failed()
    if not first.finished or first.exitstatus != TESTS_FAILED or not failed:
        why = ('pytest did not finish its session' if not first.finished
               else f'pytest exit status {first.exitstatus}')
        print(f'make test: {why}; no rerun', flush=True)
        return first.returncode or 1
    realtime = [n for n in failed if n in first.realtime]
    steady = [n for n in failed if n not in first.realtime]
    rerun: Run | None = None
    if steady:
        print(f'make test: {len(steady)} test(s) not marked {MARKER} failed: no rerun',
              flush=True)
    else:
        print(f'make test: {len(realtime)} {MARKER} test(s) failed; running them once more, '
              'on their own', flush=True)
        rerun = run_pytest([*BASE_ARGS, *realtime])

    outcomes = dict(first.outcomes)
    lines = []
    for nodeid in failed:
        if nodeid in steady:
            lines.append(f'FAILED (not {MARKER}): {nodeid}')
        elif rerun is None:
            lines.append(f'FAILED ({MARKER}, not rerun): {nodeid}')
        else:
            again = rerun.outcomes.get(nodeid)
            outcomes[nodeid] = again or ['error']  # not run again: it did not pass
            if again and not any(c in FAILING for c in again):
                lines.append(f'FLAKE (passed on rerun): {nodeid}')
            else:
                lines.append(f'FAILED (failed again on rerun): {nodeid}')
    ok = (not steady and rerun is not None and rerun.finished
          and all(line.startswith('FLAKE') for line in lines))
    counts: Counter = Counter(c for categories in outcomes.values() for c in categories)
    counts['deselected'] += first.deselected
    duration = first.duration_s + (rerun.duration_s if rerun is not None else 0.0)
    print(' make test: every test that failed in the full run '.center(80, '='))
    print('\n'.join(lines))
    print(summary_line(counts, duration), flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
