"""
The campaign stops what it started, even a process no chain holds (faults/children.py).

Each case runs in an interpreter of its own: :func:`stop_descendants` stops everything below
the process that calls it, and below pytest that may be another test's fixture.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# the campaign's side: start one child as a node, drop its Popen, then stop what is left
_CAMPAIGN = """
import json, os, signal, subprocess, sys, time
from wheelchair_control.faults.children import descendants, stop_descendants
child = subprocess.Popen([sys.executable, '-c', sys.argv[1]], stdout=subprocess.PIPE)
assert child.stdout.readline() == b'up\\n'
pid = child.pid
del child  # nothing holds this process any more (a SIGTERM inside Popen)
if sys.argv[2] == 'stopped':
    os.kill(pid, signal.SIGSTOP)
before = pid in descendants(os.getpid())
start = time.monotonic()
left = stop_descendants(grace_s=float(sys.argv[3]))
print(json.dumps({'pid': pid, 'before': before, 'left': left,
                  'after': sorted(descendants(os.getpid())),
                  'took_s': time.monotonic() - start}))
"""
# a node: SIGINT starts its controlled stop, which ends it
_CONTROLLED = ('import signal, sys, time\n'
               'signal.signal(signal.SIGINT, lambda *_: sys.exit(0))\n'
               'print("up", flush=True)\n'
               'time.sleep(60)\n')
# a hung one: it ignores SIGINT, only SIGKILL ends it
_DEAF = ('import signal, time\n'
         'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
         'print("up", flush=True)\n'
         'time.sleep(60)\n')


def _campaign(child: str, held: str, grace_s: float) -> dict:
    run = subprocess.run([sys.executable, '-c', _CAMPAIGN, child, held, str(grace_s)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


@pytest.mark.parametrize('held', ['running', 'stopped'])
def test_a_process_no_chain_holds_ends_by_its_sigint(held):
    """SIGINT (with SIGCONT for one held by SIGSTOP), well before the grace runs out."""
    out = _campaign(_CONTROLLED, held, grace_s=20.0)
    assert out['before']
    assert out['left'] == [out['pid']]
    assert out['after'] == []
    assert out['took_s'] < 20.0


def test_one_that_ignores_sigint_is_killed_after_the_grace():
    out = _campaign(_DEAF, 'running', grace_s=0.5)
    assert out['left'] == [out['pid']]
    assert out['after'] == []
    assert out['took_s'] >= 0.5
