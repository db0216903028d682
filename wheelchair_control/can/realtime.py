"""
Real-time scheduling of the bridge's SYNC thread (``realtime.priority``, ``realtime.cpus``).

As ros2_control does for its update loop: the thread that sends SYNC, the set-points and the
bridge heartbeat may run under ``SCHED_FIFO`` at a priority (1-98; 0 = off, the default), and
may be pinned to some CPUs.  On Linux both apply to the calling thread only, so with
``others_priority`` every other thread of the process goes under ``SCHED_FIFO`` too, one below:
the SYNC step is Python and needs the GIL, which any thread of the process may hold, and a
holder starved by a busier process stalls the real-time thread with it (a priority inversion;
measured in BENCHMARKS.md, "The SYNC loop under CPU starvation").  Threads started later
inherit the policy of the thread that starts them (no ``SCHED_RESET_ON_FORK``: Linux applies it
to new threads as well as to child processes).  A process
without the right (no ``rtprio`` in ``/etc/security/limits.conf``, no ``LimitRTPRIO=`` /
``CPUSchedulingPolicy=fifo`` in its systemd unit, not root) gets a warning naming what to
grant, never a crash: the loop then runs at normal priority, as it does with 0.

No ROS here; the node logs what :func:`apply_realtime` returns.
"""

from __future__ import annotations

import os
import threading
from typing import Sequence

#: Highest SCHED_FIFO priority a configuration may ask for (99 is the kernel's watchdogs').
MAX_PRIORITY = 98

#: The policy.
_FIFO = os.SCHED_FIFO

#: What to grant when the process may not use SCHED_FIFO.
HOW_TO_GRANT = ('grant it with "@realtime - rtprio 98" in /etc/security/limits.conf (and the '
                "user in group realtime), or LimitRTPRIO=98 in the bridge's systemd unit")


def apply_realtime(priority: int, cpus: Sequence[int] = (),
                   others_priority: int | None = None) -> list[str]:
    """
    Put the calling thread under ``SCHED_FIFO`` at ``priority`` and on ``cpus``.

    ``others_priority`` (1-98): every other thread of the process under ``SCHED_FIFO`` at it
    (module docstring).  Returns the warnings (empty when everything asked for was applied or
    nothing was asked).
    """
    warnings: list[str] = []
    if priority > 0 and others_priority:
        try:
            for tid in sorted(int(t) for t in os.listdir('/proc/self/task')):
                if tid != threading.get_native_id():
                    os.sched_setscheduler(tid, _FIFO, os.sched_param(int(others_priority)))
        except PermissionError:
            pass  # said below, where the calling thread is refused too
        except (OSError, ValueError) as err:
            warnings.append(f'realtime: the other threads of the process stay at normal '
                            f'priority ({err})')
    if cpus:
        try:
            os.sched_setaffinity(0, {int(c) for c in cpus})
        except (OSError, ValueError) as err:
            warnings.append(f'realtime.cpus {list(cpus)} not applied ({err}); the SYNC thread '
                            'runs on any CPU')
    if priority > 0:
        try:
            os.sched_setscheduler(0, _FIFO, os.sched_param(int(priority)))
        except PermissionError:
            warnings.append(f'realtime.priority {priority}: this process may not use '
                            f'SCHED_FIFO; {HOW_TO_GRANT}; the SYNC thread runs at normal '
                            'priority')
        except OSError as err:
            warnings.append(f'realtime.priority {priority} not applied ({err}); the SYNC '
                            'thread runs at normal priority')
    return warnings


def current_policy() -> tuple[int, int]:
    """Return the calling thread's (scheduling policy without its reset-on-fork flag, priority)."""
    return (os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
            os.sched_getparam(0).sched_priority)


__all__ = ['apply_realtime', 'current_policy', 'HOW_TO_GRANT', 'MAX_PRIORITY']
