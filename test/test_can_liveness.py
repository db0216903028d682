"""
Liveness end to end: the drives stop by themselves when the bridge's control loop stops.

The master heartbeat is produced only by the control loop (:meth:`CanMaster.tick_heartbeat`),
and the drives supervise the command stream (RPDO1 event timer, CiA 301 deadline monitoring).
The tests run the real driver against the simulated drives on python-can's ``virtual`` bus; the
drives' physics and their clock are stepped by the test, so that every deadline is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import queue
import threading
import time
import uuid

import can
from polling import wait_until
import pytest

from wheelchair_control.can.cia402 import Mode, State, SW_VOLTAGE_ENABLED
from wheelchair_control.can.drive import (Cia402Drive, DriveConfig, HeartbeatEvent,
                                          HeartbeatEventKind)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import BusError
from wheelchair_control.can.master import CanMaster
from wheelchair_control.can.sim_drive import DisableKind, EMCY_HEARTBEAT_LOST, EMCY_RPDO_TIMEOUT
from wheelchair_control.can.sim_drives import FrameLoss, SimDrivesHandle, start_sim_drives
from wheelchair_control.core.errors import ConfigError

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


# ------------------------------------------------------------------ the drives, on a stepped clock

PERIOD_S = 0.01  # the 100 Hz SYNC of the bridge
RPDO_TIMEOUT_MS = 100
MASTER_HEARTBEAT_TIMEOUT_MS = 200
QUICK_STOP_INC_S2 = 400000
SPEED_INC_S = 20000


class FakeClock:
    """A monotonic clock that the test steps (the drives' time base)."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.now_s = start_s

    def __call__(self) -> float:
        return self.now_s


def liveness_config(node_id: int, name: str, rpdo_timeout_ms: int = RPDO_TIMEOUT_MS,
                    abort_connection_option: int = 3) -> DriveConfig:
    return DriveConfig(node_id=node_id, name=name, mode=Mode.CYCLIC_SYNC_VELOCITY,
                       master_node_id=MASTER_ID,
                       master_heartbeat_timeout_ms=MASTER_HEARTBEAT_TIMEOUT_MS,
                       heartbeat_period_ms=50, profile_acceleration_inc_s2=200000,
                       profile_deceleration_inc_s2=200000,
                       quick_stop_deceleration_inc_s2=QUICK_STOP_INC_S2,
                       encoder_counts_per_rev=4096, rpdo_timeout_ms=rpdo_timeout_ms,
                       abort_connection_option=abort_connection_option)


@dataclass
class Lockstep:
    """
    The bridge's loop and the drives' physics in lock step on one fake clock.

    Each :meth:`period` sends what the bridge's control step sends (RPDOs, heartbeat tick,
    SYNC), waits until the simulated drives have handled it and the driver has their TPDOs
    (frames cross the virtual bus on notifier threads), then steps the drives' physics by one
    period and the clock with it.  Only waits on conditions, never on time.
    """

    clock: FakeClock
    master: CanMaster
    sim: SimDrivesHandle
    drives: list[Cia402Drive]
    events: queue.SimpleQueue
    last_heartbeat_s: float | None = None

    def period(self, targets: tuple[int, int] = (0, 0), *, rpdo: bool = True,
               heartbeat: bool = True, sync: bool = True) -> None:
        network = self.sim.network
        handled_before = network.frames_handled
        syncs_before = {i: s.syncs_received for i, s in self.sim.drives.items()}
        feedback = [d.feedback for d in self.drives]
        frames = 0
        if rpdo:
            for drive, target in zip(self.drives, targets):
                drive.send_setpoint(target)
            frames += len(self.drives)
        if heartbeat and self.master.tick_heartbeat(self.clock()):
            self.last_heartbeat_s = self.clock()
            frames += 1
        if sync:
            self.master.send_sync()
            frames += 1
        loss = self.sim.frame_loss
        tpdos_may_be_lost = loss is not None and loss.transmit

        def handled() -> bool:
            if network.frames_handled < handled_before + frames:
                return False
            for drive, last in zip(self.drives, feedback):  # the TPDOs of this SYNC
                sim = self.sim.drives[drive.config.node_id]
                if (sim.syncs_received > syncs_before[drive.config.node_id]
                        and sim.nmt_operational and not tpdos_may_be_lost
                        and drive.feedback is last):
                    return False
            return True

        assert wait_until(handled, period_s=0.0005)
        self.sim.step(PERIOD_S)
        self.clock.now_s += PERIOD_S

    def run(self, seconds: float, targets: tuple[int, int] = (0, 0), **kwargs) -> None:
        for _ in range(int(round(seconds / PERIOD_S))):
            self.period(targets, **kwargs)

    def enable(self) -> None:
        for drive in self.drives:
            drive.configure()
            drive.request_state(State.OPERATION_ENABLED)
        for _ in range(10):
            self.period()
            if all(d.state is State.OPERATION_ENABLED for d in self.drives):
                return
        raise AssertionError(f'not enabled: {[d.state for d in self.drives]}')

    def drain(self) -> list:
        out = []
        while not self.events.empty():
            out.append(self.events.get())
        return out

    def emcy_codes(self) -> list[int]:
        return [e.code for e in self.drain() if isinstance(e, EmcyEvent)]

    def speeds(self) -> list[float]:
        return [s.velocity_inc_s for s in self.sim.drives.values()]


def make_lockstep(configs: tuple[DriveConfig, DriveConfig] | None = None) -> Lockstep:
    channel = _channel()
    clock = FakeClock()
    sim = start_sim_drives(channel, [1, 2], physics_rate_hz=None, clock=clock)
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    master.arm_heartbeat(0.05)
    events: queue.SimpleQueue = queue.SimpleQueue()
    configs = configs or (liveness_config(1, 'left'), liveness_config(2, 'right'))
    drives = [Cia402Drive(master.network, config, events) for config in configs]
    return Lockstep(clock, master, sim, drives, events)


@pytest.fixture
def lockstep():
    made = make_lockstep()
    yield made
    made.master.close()
    made.sim.stop()


def test_configure_writes_the_rpdo_event_timer(lockstep):
    for drive in lockstep.drives:
        drive.configure()
        assert drive.node.sdo[0x1400][5].raw == RPDO_TIMEOUT_MS  # read back from the drive
        sim = lockstep.sim.drives[drive.config.node_id]
        assert sim.rpdo_timeout_s == pytest.approx(RPDO_TIMEOUT_MS / 1000.0)
        assert drive.node.sdo[0x1400][0].raw == 5  # highest sub-index supported


def test_drive_stops_when_rpdos_stop_while_heartbeat_and_sync_go_on(lockstep):
    lockstep.enable()
    lockstep.run(0.5, (SPEED_INC_S, SPEED_INC_S))
    assert lockstep.speeds() == pytest.approx([SPEED_INC_S] * 2, abs=10)
    lockstep.emcy_codes()
    # The RPDOs stop (a hung command path); heartbeat and SYNC go on.
    for _ in range(RPDO_TIMEOUT_MS // 10 - 1):
        lockstep.period(rpdo=False)
    assert all(s.state is State.OPERATION_ENABLED for s in lockstep.sim.drives.values())
    lockstep.run(0.02, rpdo=False)
    assert all(s.state is State.QUICK_STOP_ACTIVE for s in lockstep.sim.drives.values())
    assert all(s.rpdo_timed_out and not s.heartbeat_lost for s in lockstep.sim.drives.values())
    # Stopped on the quick-stop ramp (20000 inc/s at 400000 inc/s^2: 50 ms), then the 20 ms
    # velocity loop settles.
    lockstep.run(0.25, rpdo=False)
    assert lockstep.speeds() == pytest.approx([0.0, 0.0], abs=1.0)
    assert all(s.emcy_sent == [EMCY_RPDO_TIMEOUT] for s in lockstep.sim.drives.values())
    assert wait_until(lambda: all(d.last_emcy is not None for d in lockstep.drives))
    for drive in lockstep.drives:
        assert drive.last_emcy.code == EMCY_RPDO_TIMEOUT
        assert drive.last_emcy.register & 0x10  # the communication bit of the error register


def test_rpdo_deadline_starts_at_the_first_rpdo(lockstep):
    for drive in lockstep.drives:
        drive.configure()
    lockstep.run(0.5, rpdo=False)  # configured, no RPDO yet: nothing to supervise
    assert not any(s.rpdo_timed_out for s in lockstep.sim.drives.values())
    assert not any(s.emcy_sent for s in lockstep.sim.drives.values())


def test_drive_stops_when_the_heartbeat_ticks_stop():
    # An RPDO deadline longer than the heartbeat's, so that the consumer acts first.
    made = make_lockstep((liveness_config(1, 'left', rpdo_timeout_ms=1000),
                          liveness_config(2, 'right', rpdo_timeout_ms=1000)))
    try:
        made.enable()
        made.run(0.5, (SPEED_INC_S, SPEED_INC_S))
        last_heartbeat_s = made.last_heartbeat_s
        # The loop stops ticking the heartbeat and sending setpoints; SYNC goes on.
        timeout_s = MASTER_HEARTBEAT_TIMEOUT_MS / 1000.0
        while made.clock() < last_heartbeat_s + timeout_s - PERIOD_S:
            made.period(rpdo=False, heartbeat=False)
        assert all(s.state is State.OPERATION_ENABLED for s in made.sim.drives.values())
        made.run(2 * PERIOD_S, rpdo=False, heartbeat=False)
        sims = made.sim.drives.values()
        assert all(s.heartbeat_lost and s.state is State.QUICK_STOP_ACTIVE for s in sims)
        assert all(not s.rpdo_timed_out for s in sims)
        assert all(s.emcy_sent == [EMCY_HEARTBEAT_LOST] for s in sims)
        made.run(0.25, rpdo=False, heartbeat=False)
        assert made.speeds() == pytest.approx([0.0, 0.0], abs=1.0)
    finally:
        made.master.close()
        made.sim.stop()


def test_rpdo_timeout_with_abort_option_fault():
    made = make_lockstep((liveness_config(1, 'left', abort_connection_option=1),
                          liveness_config(2, 'right', abort_connection_option=1)))
    try:
        made.enable()
        made.run(0.2, (SPEED_INC_S, SPEED_INC_S))
        made.run(0.3, rpdo=False)
        assert all(s.state is State.FAULT for s in made.sim.drives.values())
        assert all(s.error_code == EMCY_RPDO_TIMEOUT for s in made.sim.drives.values())
        assert made.speeds() == pytest.approx([0.0, 0.0], abs=1.0)
    finally:
        made.master.close()
        made.sim.stop()


def test_rpdo_timeout_must_not_be_disabled():
    with pytest.raises(ConfigError, match='rpdo_timeout_ms'):
        liveness_config(1, 'left', rpdo_timeout_ms=0)


# ------------------------------------------------------------- a drive leaves Operation Enabled


@pytest.mark.parametrize('kind, stopped', [
    (DisableKind.QUICK_STOP_INPUT, State.QUICK_STOP_ACTIVE),
    (DisableKind.STO, State.SWITCH_ON_DISABLED),
    (DisableKind.UNDERVOLTAGE, State.SWITCH_ON_DISABLED)])
def test_inject_disable_leaves_operation_enabled_without_a_fault(lockstep, kind, stopped):
    lockstep.enable()
    targets = (SPEED_INC_S, SPEED_INC_S)
    lockstep.run(0.3, targets)
    left, right = lockstep.sim.drives[1], lockstep.sim.drives[2]
    left.inject_disable(kind)
    assert left.disable_input is kind
    lockstep.period(targets)
    assert left.state is stopped and lockstep.drives[0].state is stopped  # in the statusword
    voltage_enabled = bool(lockstep.drives[0].feedback.statusword & SW_VOLTAGE_ENABLED)
    assert voltage_enabled is (kind is DisableKind.QUICK_STOP_INPUT)
    # The master goes on asking for Operation Enabled: while held, the drive does not go back.
    speeds = []
    for _ in range(30):
        lockstep.period(targets)
        speeds.append(left.velocity_inc_s)
        assert left.state is stopped
    # Ramped down no harder than the quick-stop deceleration (400000 inc/s^2: 4000 inc/s a
    # period; speeds[1] is three periods after the injection), to a standstill.
    assert speeds[1] >= SPEED_INC_S - 3 * PERIOD_S * QUICK_STOP_INC_S2 - 1.0
    assert all(b <= a + 1e-9 for a, b in zip(speeds, speeds[1:]))
    assert abs(speeds[-1]) < 1.0
    assert right.state is State.OPERATION_ENABLED  # the other drive knows nothing
    assert right.velocity_inc_s == pytest.approx(SPEED_INC_S, abs=10)
    assert left.active_fault is None and not left.emcy_sent and left.error_code == 0
    left.release_disable()
    assert left.disable_input is None
    assert left.state is stopped  # released: no motion until the master enables it again
    for _ in range(5):
        lockstep.period(targets)
    assert left.state is State.OPERATION_ENABLED


def test_inject_disable_holds_against_every_controlword(lockstep):
    lockstep.enable()
    sim = lockstep.sim.drives[1]
    sim.inject_disable(DisableKind.STO)
    for target in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
        lockstep.drives[0].request_state(target)
        for _ in range(5):
            lockstep.period()
            assert sim.state is State.SWITCH_ON_DISABLED


# ------------------------------------------------------------------ reboot (power cycle) mid-run


def test_reboot_mid_run_boots_up_and_loses_the_configuration(lockstep):
    lockstep.enable()
    targets = (SPEED_INC_S, SPEED_INC_S)
    lockstep.run(0.3, targets)
    sim = lockstep.sim.drives[1]
    lockstep.drain()
    sim.reboot()
    assert wait_until(lambda: any(isinstance(e, HeartbeatEvent) and e.node_id == 1
                                  and e.kind is HeartbeatEventKind.BOOTUP
                                  for e in lockstep.drain()))
    assert sim.state is State.SWITCH_ON_DISABLED and not sim.nmt_operational
    # What the master wrote by SDO is gone: EDS defaults again.
    assert sim.rpdo_timeout_s == 0.0
    assert sim.sdo_variable(0x1016, 1).raw == 0
    assert sim.sdo_variable(0x1017).raw == 0
    assert sim.mode == 0
    lockstep.run(0.3, targets)  # pre-operational: the RPDOs do nothing, the brake stops it
    assert sim.state is State.SWITCH_ON_DISABLED
    assert abs(sim.velocity_inc_s) < 1.0
    assert lockstep.sim.drives[2].state is State.OPERATION_ENABLED
    # Configured again, it runs again.
    lockstep.drives[0].configure()
    lockstep.drives[0].request_state(State.OPERATION_ENABLED)
    for _ in range(10):
        lockstep.period(targets)
    assert sim.state is State.OPERATION_ENABLED
    assert sim.rpdo_timeout_s == pytest.approx(RPDO_TIMEOUT_MS / 1000.0)


def test_reboot_keeps_the_drive_s_stored_settings():
    channel = _channel()
    sim = start_sim_drives(channel, [1], physics_rate_hz=None, encoder_counts_per_rev=1024,
                           gear_ratio=30)
    try:
        drive = sim.drives[1]
        drive.reboot()
        assert drive.sdo_variable(0x608F, 1).raw == 1024  # non-volatile, as on a real drive
        assert drive.sdo_variable(0x6091, 1).raw == 30
    finally:
        sim.stop()


# ------------------------------------------------------------------ frame loss


@pytest.mark.parametrize('probability', [0.01, 0.1, 0.5])
def test_frame_loss_rate_is_as_set_and_seeded(probability):
    n = 10000
    loss, again = FrameLoss(probability, seed=7), FrameLoss(probability, seed=7)
    decisions = [loss.drop_received(0x80) for _ in range(n)]
    assert decisions == [again.drop_received(0x80) for _ in range(n)]  # the same every run
    assert decisions != [FrameLoss(probability, seed=8).drop_received(0x80) for _ in range(n)]
    sigma = math.sqrt(probability * (1.0 - probability) / n)
    assert sum(decisions) / n == pytest.approx(probability, abs=4 * sigma)
    assert (loss.received, loss.received_dropped, loss.sent) == (n, sum(decisions), 0)
    sent = [loss.drop_sent(0x181) for _ in range(n)]
    assert sum(sent) / n == pytest.approx(probability, abs=4 * sigma)
    assert (loss.sent, loss.sent_dropped) == (n, sum(sent))


def test_frame_loss_spares_configuration_and_the_directions_not_chosen():
    loss = FrameLoss(1.0, seed=1, transmit=False)
    assert loss.drop_received(0x201) and loss.drop_received(0x77F) and loss.drop_received(0x80)
    assert not loss.drop_received(0x000) and not loss.drop_received(0x601)  # NMT, SDO
    assert not loss.drop_sent(0x181)
    assert FrameLoss(1.0, configuration=True).drop_received(0x601)
    with pytest.raises(ValueError, match='probability'):
        FrameLoss(1.5)


def test_frame_loss_on_the_bus_received_and_sent(lockstep):
    lockstep.enable()
    sims = lockstep.sim
    spy = can.Bus(interface='virtual', channel=lockstep.master.channel,
                  receive_own_messages=False,
                  can_filters=[{'can_id': 0x181, 'can_mask': 0x7FF},
                               {'can_id': 0x182, 'can_mask': 0x7FF}])  # the TPDO1s
    try:
        loss = sims.set_frame_loss(0.1, seed=3)
        assert sims.frame_loss is loss
        syncs = {i: s.syncs_received for i, s in sims.drives.items()}
        n = 1000
        for _ in range(n):
            lockstep.period()
        received_syncs = [s.syncs_received - syncs[i] for i, s in sims.drives.items()]
        # every frame the drives were sent is decided once: 2 RPDOs, SYNC, 1 in 5 a heartbeat
        assert loss.received == n * 3 + n // 5
        dropped_syncs = n - received_syncs[0]
        assert received_syncs[0] == received_syncs[1]  # one decision for both drives
        assert dropped_syncs / n == pytest.approx(0.1, abs=0.04)
        tpdos = 0
        while spy.recv(timeout=0.2) is not None:
            tpdos += 1
        sent_tpdos = 2 * received_syncs[0]  # TPDO1 on each SYNC handled, per drive
        assert tpdos / sent_tpdos == pytest.approx(0.9, abs=0.04)
        assert sims.set_frame_loss(0.0) is None and sims.frame_loss is None
    finally:
        spy.shutdown()


def test_one_percent_loss_is_ridden_through(lockstep):
    lockstep.enable()
    lockstep.sim.set_frame_loss(0.01, seed=11, transmit=False)
    lockstep.run(10.0, (SPEED_INC_S, SPEED_INC_S))  # 1000 periods, about 30 frames lost
    assert lockstep.sim.frame_loss.received_dropped > 10
    assert all(s.state is State.OPERATION_ENABLED for s in lockstep.sim.drives.values())
    assert not any(s.emcy_sent for s in lockstep.sim.drives.values())


# ------------------------------------------------------------------ end to end, in real time

#: Speed below which a wheel is at a standstill [inc/s] (0.004 rad/s of wheel, 0.7 mm/s).
STANDSTILL_INC_S = 50.0
#: Settling of the simulated 20 ms velocity loop after the ramp, to STANDSTILL_INC_S [s].
VELOCITY_LOOP_SETTLE_S = 0.1
#: Scheduling margin of a loaded two-core test machine [s].
MARGIN_S = 0.3


@pytest.mark.realtime
def test_drives_stop_by_themselves_when_the_control_loop_stops():
    channel = _channel()
    sim = start_sim_drives(channel, [1, 2])  # physics thread on the wall clock
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    try:
        master.arm_heartbeat(0.05)
        drives = [Cia402Drive(master.network, liveness_config(1, 'left')),
                  Cia402Drive(master.network, liveness_config(2, 'right'))]
        for drive in drives:
            drive.configure()
            drive.request_state(State.OPERATION_ENABLED)
        stop = threading.Event()
        last_sent: list[float] = []

        def control_loop() -> None:  # what the bridge's SYNC thread sends, nothing else
            next_s = time.monotonic()
            while not stop.is_set():
                for drive in drives:
                    drive.send_setpoint(SPEED_INC_S)
                master.send_sync()
                master.tick_heartbeat()
                last_sent[:] = [time.monotonic()]
                next_s += PERIOD_S
                time.sleep(max(0.0, next_s - time.monotonic()))

        thread = threading.Thread(target=control_loop, name='test-control-loop', daemon=True)
        thread.start()
        sims = list(sim.drives.values())
        assert wait_until(lambda: all(s.state is State.OPERATION_ENABLED
                                      and abs(s.velocity_inc_s - SPEED_INC_S) < 10
                                      for s in sims))
        stop.set()  # the loop hangs: the bus, the master and the drives stay as they are
        thread.join(timeout=RECV_TIMEOUT_S)
        hung_at = last_sent[0]

        def stopped() -> bool:
            return all(s.state is not State.OPERATION_ENABLED
                       and abs(s.velocity_inc_s) < STANDSTILL_INC_S for s in sims)

        assert wait_until(stopped, period_s=0.002)
        took_s = time.monotonic() - hung_at
        bound_s = (RPDO_TIMEOUT_MS / 1000.0 + SPEED_INC_S / QUICK_STOP_INC_S2
                   + VELOCITY_LOOP_SETTLE_S + MARGIN_S)
        assert took_s <= bound_s, f'standstill {took_s:.3f} s after the loop hung'
        # the RPDO deadline, 100 ms, acted before the heartbeat consumer, 200 ms
        assert all(s.emcy_sent and s.emcy_sent[0] == EMCY_RPDO_TIMEOUT for s in sims)
        assert all(s.state is State.QUICK_STOP_ACTIVE for s in sims)
    finally:
        master.close()
        sim.stop()
