"""
Liveness end to end: the drives stop by themselves when the bridge's control loop stops.

The master heartbeat is produced only by the control loop (:meth:`CanMaster.tick_heartbeat`),
and the drives supervise the command stream (RPDO1 event timer, CiA 301 deadline monitoring).
The tests run the real driver against the simulated drives on python-can's ``virtual`` bus; the
drives' physics and their clock are stepped by the test, so that every deadline is exact.
"""

from __future__ import annotations

import uuid

import can
import pytest

from wheelchair_control.can.errors import BusError
from wheelchair_control.can.master import CanMaster

MASTER_ID = 127
#: Longest wait for frames to cross the virtual bus [s] (they take well under a millisecond).
RECV_TIMEOUT_S = 2.0


def _channel() -> str:
    return f'test-liveness-{uuid.uuid4().hex}'


def _heartbeats(spy: can.BusABC, expected: int, settle_s: float = 0.1) -> int:
    """Count the master's heartbeat frames on ``spy``: wait for ``expected``, then settle."""
    count = 0
    timeout = RECV_TIMEOUT_S
    while True:
        msg = spy.recv(timeout=timeout if count < expected else settle_s)
        if msg is None:
            return count
        if msg.arbitration_id == 0x700 + MASTER_ID:
            assert list(msg.data) == [0x05]  # NMT Operational
            count += 1


@pytest.fixture
def master_and_spy():
    channel = _channel()
    spy = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    yield master, spy
    master.close()
    spy.shutdown()


def test_heartbeat_frames_appear_only_when_ticked(master_and_spy):
    master, spy = master_and_spy
    master.arm_heartbeat(0.05)
    assert master.heartbeat_running
    # Armed, but no control step: no frame at all (a send_periodic task would send 4 here).
    assert _heartbeats(spy, 0, settle_s=0.2) == 0
    # One second of 100 Hz control steps on a stepped clock: one frame per 50 ms.
    sent = [master.tick_heartbeat(10.0 + 0.01 * i) for i in range(100)]
    assert sent.count(True) == 20
    assert [i for i, s in enumerate(sent) if s][:3] == [0, 5, 10]
    assert _heartbeats(spy, 20) == 20
    # The steps stop (the loop hangs): the frames stop.
    assert _heartbeats(spy, 0, settle_s=0.2) == 0


def test_heartbeat_keeps_its_period_on_a_jittery_loop(master_and_spy):
    master, _ = master_and_spy
    master.arm_heartbeat(0.05)
    times = [0.0]
    for i in range(1, 1000):  # 10 ms steps, each up to 3 ms late
        times.append(0.01 * i + 0.003 * ((i * 7) % 4) / 3)
    sent = [t for t in times if master.tick_heartbeat(t)]
    gaps = [b - a for a, b in zip(sent, sent[1:])]
    assert max(gaps) <= 0.05 + 0.01 + 0.003 + 1e-9  # at most one step late
    assert min(gaps) >= 0.05 - 0.003 - 1e-9
    assert len(sent) == pytest.approx(200, abs=2)  # no drift: the mean period is 50 ms


def test_heartbeat_late_loop_sends_once_then_resumes_the_period(master_and_spy):
    master, _ = master_and_spy
    master.arm_heartbeat(0.05)
    assert master.tick_heartbeat(0.0)
    assert master.tick_heartbeat(0.5)  # a 0.5 s stall: one frame, not ten to catch up
    assert not master.tick_heartbeat(0.51)
    assert master.tick_heartbeat(0.55)


def test_heartbeat_stopped_or_unarmed_sends_nothing(master_and_spy):
    master, spy = master_and_spy
    assert not master.heartbeat_running
    assert not master.tick_heartbeat(0.0)  # never armed
    master.arm_heartbeat(0.05)
    assert master.tick_heartbeat(1.0)
    master.stop_heartbeat()
    assert not master.heartbeat_running
    assert not any(master.tick_heartbeat(1.0 + 0.01 * i) for i in range(1, 50))
    assert _heartbeats(spy, 1) == 1


def test_heartbeat_send_error_stops_it_and_raises(master_and_spy, monkeypatch):
    master, _ = master_and_spy
    master.arm_heartbeat(0.05)
    assert master.tick_heartbeat(0.0)

    def refuse(*args, **kwargs):
        raise can.CanOperationError('transmit buffer full')

    monkeypatch.setattr(master.bus, 'send', refuse)
    with pytest.raises(BusError, match='heartbeat'):
        master.tick_heartbeat(0.05)
    assert not master.heartbeat_running
    assert master.send_errors == 1
    monkeypatch.undo()
    assert not master.tick_heartbeat(0.1)  # stays stopped until armed again
    master.arm_heartbeat(0.05)
    assert master.tick_heartbeat(0.1)


def test_heartbeat_period_must_be_positive(master_and_spy):
    master, _ = master_and_spy
    with pytest.raises(ValueError, match='period'):
        master.arm_heartbeat(0.0)
