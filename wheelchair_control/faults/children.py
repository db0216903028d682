"""
The campaign's last word on the processes it started: none outlives it.

Every chain stops the processes it holds in its ``finally``.  A SIGTERM that lands while
``subprocess.Popen`` is between its fork and its return raises ``SystemExit`` before the chain
holds the new process (CI once left a bridge running that way).  :func:`stop_descendants` runs
as the campaign ends and stops whatever still lives below it, found in ``/proc``: first SIGINT
(the nodes' controlled stop), SIGKILL after ``grace_s``.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import time

#: Seconds a leftover process has for its controlled stop before SIGKILL.
GRACE_S = 10.0


def descendants(pid: int) -> set[int]:
    """Return the pids of every living process below ``pid`` (from ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue  # gone meanwhile
        if fields[0] != 'Z':
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _reap() -> None:
    """Collect this process's ended children (zombies) without blocking."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def stop_descendants(grace_s: float = GRACE_S) -> list[int]:
    """
    Stop every process below this one: SIGINT, then SIGKILL after ``grace_s`` seconds.

    Returns the pids that were still running (empty when the chains stopped all they started).
    """
    left = sorted(descendants(os.getpid()))
    for pid in left:
        _signal(pid, signal.SIGINT)
        _signal(pid, signal.SIGCONT)  # one held by SIGSTOP takes its SIGINT now
    deadline = time.monotonic() + grace_s
    while True:
        _reap()
        alive = descendants(os.getpid()) & set(left)
        if not alive:
            return left
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    for pid in alive:
        _signal(pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    while descendants(os.getpid()) & alive and time.monotonic() < deadline:
        _reap()
        time.sleep(0.05)
    _reap()
    return left


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass
