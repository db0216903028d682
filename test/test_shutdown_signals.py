"""
Shutdown by any signal ends in a controlled stop (issue 17 item 1).

A terminal's Ctrl-C reaches the whole process group and ``ros2 launch`` forwards another
SIGINT: the second one used to raise ``KeyboardInterrupt`` inside the bridge's ramp-down, so
the last moving set-point stayed on the bus.  Here a node whose ``destroy_node`` takes 1 s (as
the bridge's bounded stop does) gets a SIGINT, then a second SIGINT and a SIGTERM during that
stop: the stop runs to its end, without a traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from wheelchair_control.nodes.common import signals_deferred

pytestmark = [pytest.mark.ros]

NODE = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from wheelchair_control.nodes.common import run_node

    class Slow(Node):
        def __init__(self):
            super().__init__('slow_stop')
            self.ticks = 0
            self.create_timer(0.05, self.tick)

        def tick(self):
            self.ticks += 1
            if self.ticks == 1:  # the executor spins
                print('spinning', flush=True)

        def destroy_node(self):
            print('stopping', flush=True)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                time.sleep(0.01)
            print('stopped cleanly', flush=True)
            super().destroy_node()

    sys.exit(run_node(Slow, sys.argv))
""")


def test_signals_during_the_stop_wait_for_it():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-c', NODE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == 'spinning'
        proc.send_signal(signal.SIGINT)
        assert proc.stdout.readline().strip() == 'stopping'
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)   # launch's forwarded SIGINT
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'stopped cleanly' in out, (out, err)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert 'SIGINT: stopping the drives first' in err
    assert 'SIGTERM: stopping the drives first' in err
    assert proc.returncode == 0, (proc.returncode, err)


def test_signals_deferred_notes_and_restores():
    before = signal.getsignal(signal.SIGINT)
    with signals_deferred() as came:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs in the main thread between bytecodes
    assert came == [signal.SIGINT]
    assert signal.getsignal(signal.SIGINT) is before
