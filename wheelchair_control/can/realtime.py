"""
Real-time scheduling of the bridge's SYNC thread (``realtime.priority``, ``realtime.cpus``).

As ros2_control does for its update loop: the thread that sends SYNC, the set-points and the
bridge heartbeat may run under ``SCHED_FIFO`` at a priority (1-98; 0 = off, the default), and
may be pinned to some CPUs.  On Linux both apply to the calling thread only.  A process
without the right (no ``rtprio`` in ``/etc/security/limits.conf``, no ``LimitRTPRIO=`` /
``CPUSchedulingPolicy=fifo`` in its systemd unit, not root) gets a warning naming what to
grant, never a crash: the loop then runs at normal priority, as it does with 0.

No ROS here; the node logs what :func:`apply_realtime` returns.
"""

from __future__ import annotations

import os
from typing import Sequence

#: Highest SCHED_FIFO priority a configuration may ask for (99 is the kernel's watchdogs').
MAX_PRIORITY = 98

#: What to grant when the process may not use SCHED_FIFO.
HOW_TO_GRANT = ('grant it with "@realtime - rtprio 98" in /etc/security/limits.conf (and the '
                "user in group realtime), or LimitRTPRIO=98 in the bridge's systemd unit")


def apply_realtime(priority: int, cpus: Sequence[int] = ()) -> list[str]:
    """
    Put the calling thread under ``SCHED_FIFO`` at ``priority`` and on ``cpus``.

    Returns the warnings (empty when everything asked for was applied or nothing was asked).
    """
    warnings: list[str] = []
    if cpus:
        try:
            os.sched_setaffinity(0, {int(c) for c in cpus})
        except (OSError, ValueError) as err:
            warnings.append(f'realtime.cpus {list(cpus)} not applied ({err}); the SYNC thread '
                            'runs on any CPU')
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        except PermissionError:
            warnings.append(f'realtime.priority {priority}: this process may not use '
                            f'SCHED_FIFO; {HOW_TO_GRANT}; the SYNC thread runs at normal '
                            'priority')
        except OSError as err:
            warnings.append(f'realtime.priority {priority} not applied ({err}); the SYNC '
                            'thread runs at normal priority')
    return warnings


def current_policy() -> tuple[int, int]:
    """Return the calling thread's (scheduling policy, priority)."""
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


__all__ = ['apply_realtime', 'current_policy', 'HOW_TO_GRANT', 'MAX_PRIORITY']
