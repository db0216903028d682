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

from polling import wait_until
import pytest

from wheelchair_control.nodes.common import signals_deferred

pytestmark = [pytest.mark.ros]

NODE = textwrap.dedent("""
    import os, sys, time
    from rclpy.node import Node
    from wheelchair_control.nodes.common import run_node

    GO = sys.argv[1]  # the test creates it once its signals are sent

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
            end = time.monotonic() + 20.0  # a bounded stop, as the bridge's
            while not os.path.exists(GO) and time.monotonic() < end:
                time.sleep(0.01)
            print('stopped cleanly', flush=True)
            super().destroy_node()

    sys.exit(run_node(Slow, sys.argv[:1]))
""")


def _line_with(stream, text: str, lines: int = 50) -> bool:
    """Read ``stream`` up to the line holding ``text`` (other log lines may come first)."""
    for _ in range(lines):
        line = stream.readline()
        if not line:
            return False
        if text in line:
            return True
    return False


def test_signals_during_the_stop_wait_for_it(tmp_path):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    go = tmp_path / 'go'
    proc = subprocess.Popen([sys.executable, '-c', NODE, str(go)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stderr is not None
        assert proc.stdout.readline().strip() == 'spinning'
        proc.send_signal(signal.SIGINT)
        assert proc.stdout.readline().strip() == 'stopping'
        # the stop waits for the test: each signal lands inside it, whatever the timing
        proc.send_signal(signal.SIGINT)   # launch's forwarded SIGINT
        assert _line_with(proc.stderr, 'SIGINT: stopping the drives first')
        proc.send_signal(signal.SIGTERM)
        assert _line_with(proc.stderr, 'SIGTERM: stopping the drives first')
        go.touch()
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'stopped cleanly' in out, (out, err)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert proc.returncode == 0, (proc.returncode, err)


def test_signals_deferred_notes_and_restores():
    before = signal.getsignal(signal.SIGINT)
    with signals_deferred() as came:
        os.kill(os.getpid(), signal.SIGINT)
        # the handler runs in the main thread at its next bytecode: a bounded poll, not a nap
        assert wait_until(lambda: came, timeout_s=5.0)
    assert came == [signal.SIGINT]
    assert signal.getsignal(signal.SIGINT) is before
