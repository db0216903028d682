"""The SYNC thread's real-time scheduling (``can.realtime``): its process one below, no crash."""

from __future__ import annotations

import os
import threading

import pytest

from wheelchair_control.can.realtime import apply_realtime, current_policy


def _in_thread(fn):
    out = {}
    thread = threading.Thread(target=lambda: out.update(result=fn()))
    thread.start()
    thread.join()
    return out['result']


def test_off_changes_nothing():
    before = current_policy()
    assert apply_realtime(0) == []
    assert current_policy() == before


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs the right (root here)')
def test_fifo_applies_to_the_calling_thread_only():
    main_before = current_policy()

    def run():
        warnings = apply_realtime(10, (0,))
        return warnings, current_policy(), os.sched_getaffinity(0)

    warnings, policy, cpus = _in_thread(run)
    assert warnings == []
    assert policy == (os.SCHED_FIFO, 10)
    assert cpus == {0}
    assert current_policy() == main_before  # the rest of the process is not touched


def test_what_cannot_be_applied_is_a_warning_not_a_crash():
    def run():
        return apply_realtime(0, (4096,))  # no such CPU

    warnings = _in_thread(run)
    assert len(warnings) == 1 and 'realtime.cpus' in warnings[0]


@pytest.mark.skipif(os.geteuid() != 0, reason='drops to an unprivileged user (root here)')
def test_without_the_right_the_warning_says_what_to_grant():
    """A process without rtprio (a child that became user nobody) gets the warning, runs on."""
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: no imports, no threads of its own; only os calls, then _exit
        try:
            os.setgid(65534)
            os.setuid(65534)
            text = repr((apply_realtime(50), current_policy()))
            os.write(write_fd, text.encode())
        finally:
            os._exit(0)
    os.close(write_fd)
    with os.fdopen(read_fd) as pipe:
        text = pipe.read()
    os.waitpid(pid, 0)
    assert 'may not use SCHED_FIFO' in text and 'LimitRTPRIO' in text, text
    assert text.endswith(f'({os.SCHED_OTHER}, 0))'), text


#: Run in a process of its own (the test process must not stay under SCHED_FIFO): a helper
#: thread, then apply_realtime with others_priority from a third thread; print each thread's
#: policy, a thread's started after, and a child process's.
_PROCESS_SCRIPT = """
import os, subprocess, sys, threading
from wheelchair_control.can.realtime import apply_realtime, current_policy
seen = {}
hold = threading.Event()
def helper():
    hold.wait()
    seen['helper'] = current_policy()
h = threading.Thread(target=helper)
h.start()
def sync():
    seen['warnings'] = apply_realtime(10, (), 9)
    seen['sync'] = current_policy()
    child = [sys.executable, '-c', 'import os; print(os.sched_getscheduler(0))']
    seen['child'] = subprocess.run(child, capture_output=True, text=True).stdout.strip()
    late = threading.Thread(target=lambda: seen.update(late=current_policy()))
    late.start(); late.join()
t = threading.Thread(target=sync)
t.start(); t.join()
hold.set(); h.join()
seen['main'] = current_policy()
print(repr(seen))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs the right (root here)')
def test_the_other_threads_of_the_process_go_one_below_and_later_threads_inherit():
    """The SYNC step needs the GIL: a starved thread of the same process must not hold it."""
    import ast
    import subprocess
    import sys

    out = subprocess.run([sys.executable, '-c', _PROCESS_SCRIPT], capture_output=True,
                         text=True, timeout=60)
    seen = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    assert seen['warnings'] == []
    assert seen['sync'] == (os.SCHED_FIFO, 10)
    assert seen['helper'] == (os.SCHED_FIFO, 9)
    assert seen['main'] == (os.SCHED_FIFO, 9)
    assert seen['late'] == (os.SCHED_FIFO, 10)  # a thread the SYNC thread starts later
    assert seen['child'] == str(os.SCHED_FIFO)  # the bridge starts no process
