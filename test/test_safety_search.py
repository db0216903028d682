"""
The search over fault schedules, as tests: hypothesis over schedules, and the regression cases.

``test_no_schedule_breaks_an_invariant`` draws schedules with hypothesis (derandomized: the same
examples every run, a budget of about a minute in all) and runs each through the whole chain
(:mod:`wheelchair_control.chain`); a schedule that breaks an invariant shrinks to a minimal one,
which hypothesis prints (save it under ``test/data/search_regressions/`` to keep it).
``test_regression_case`` replays every case kept there: each is a schedule a search found to
break an invariant, and must not any more; a case still open (its ``"open"`` says why) is a
strict xfail: it fails the suite the day it passes, so that the mark goes.
"""

from __future__ import annotations

import json
from pathlib import Path

from hypothesis import given, HealthCheck, settings
import pytest

from wheelchair_control.chain.search import load_case, quiet
from wheelchair_control.chain.sim import ChainSim
from wheelchair_control.chain.strategies import schedules

quiet()

CASES_DIR = Path(__file__).parent / 'data' / 'search_regressions'
CASES = sorted(CASES_DIR.glob('*.json'))


def _case(path: Path):
    """Return the parameter of one case: an open one (``"open"``: why) is a strict xfail."""
    reason = json.loads(path.read_text()).get('open')
    marks = [pytest.mark.xfail(strict=True, reason=f'open: {reason}')] if reason else []
    return pytest.param(path, marks=marks, id=path.stem)


#: Schedules the hypothesis test draws (about 0.5 s of CPU each).
EXAMPLES = 60


@pytest.fixture(scope='module', autouse=True)
def _draws_independent_of_the_session():
    """
    Keep the package's constants out of hypothesis' draws while this module runs.

    Hypothesis mixes constants from the local modules imported so far into its draws, so the
    derandomized examples depended on which tests ran before (``make test`` drew a torque-mode
    schedule that a run of this file alone did not, issue 18): without them they are the same
    in every session.
    """
    from hypothesis.internal.conjecture import providers

    saved = providers._get_local_constants
    empty = type(providers._local_constants)(
        integers=providers.SortedSet(), floats=providers.SortedSet(key=providers.float_to_int),
        bytes=providers.SortedSet(), strings=providers.SortedSet())
    providers._get_local_constants = lambda: empty
    providers.CONSTANTS_CACHE.cache.clear()
    yield
    providers._get_local_constants = saved
    providers.CONSTANTS_CACHE.cache.clear()


def _describe(report) -> str:
    return '; '.join(f'{v.invariant} at {v.t_s:.3f} s: {v.detail}'
                     for v in report.violations.values())


@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
          print_blob=True)
@given(schedule=schedules(max_faults=3, duration_s=4.0))
def test_no_schedule_breaks_an_invariant(schedule):
    report = ChainSim(schedule).run()
    assert report.ok, f'{_describe(report)}\nschedule: {schedule.to_json()}'


@pytest.mark.parametrize('path', [_case(p) for p in CASES])
def test_regression_case(path):
    schedule, recorded = load_case(path)
    report = ChainSim(schedule).run()
    assert report.ok, (f'{path.name} ({recorded.get("finding", "")}): {_describe(report)}')


def test_the_regression_cases_parse():
    for path in CASES:
        schedule, recorded = load_case(path)
        # something the search drew: an event, or the drive mode or the slope (a schedule in
        # profile torque mode that breaks an invariant without any event is a finding too)
        assert (schedule.faults or schedule.joystick or schedule.requests or schedule.params
                or schedule.drive_mode != 'cyclic_sync_velocity' or schedule.slope_deg)
        assert recorded['violations']
