"""Polling helper of the CAN tests: wait for a condition, optionally acting meanwhile."""

from __future__ import annotations

import time
from typing import Callable

#: Longest wait for a condition on the bus [s]; the conditions come true within a few periods.
WAIT_S = 5.0


def wait_until(predicate: Callable[[], bool], timeout_s: float = WAIT_S,
               tick: Callable[[], None] | None = None, period_s: float = 0.01) -> bool:
    """Call ``tick`` then test ``predicate`` every ``period_s`` until true or ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if tick is not None:
            tick()
        if predicate():
            return True
        time.sleep(period_s)
    return predicate()
