"""
The CiA 402 driver against simulated drives on python-can's virtual bus.

Real parts: canopen ``RemoteNode`` (via :class:`Cia402Drive`) on one bus connection, canopen
``LocalNode`` drives (:class:`SimDrive`) on another, both on the same virtual channel.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import queue
import time
from typing import Callable
import uuid

import can
from polling import wait_until
import pytest

from wheelchair_control.can.cia402 import Mode, State
from wheelchair_control.can.drive import (Cia402Drive, DriveConfig, Feedback, HeartbeatEvent,
                                          HeartbeatEventKind)
from wheelchair_control.can.emcy import EmcyEvent
from wheelchair_control.can.errors import DriveConfigError, DriveTimeoutError
from wheelchair_control.can.master import CanMaster
from wheelchair_control.can.odometry import EncoderOdometry
from wheelchair_control.can.sim_drive import EMCY_HEARTBEAT_LOST, FaultKind, SimDriveParams
from wheelchair_control.can.sim_drives import SimDrivesHandle, start_sim_drives
from wheelchair_control.can.units import DriveGeometry, position_delta_inc, TorqueModel

#: Longest wait for a condition on the bus [s]; the conditions come true within a few periods.
WAIT_S = 5.0
SYNC_PERIOD_S = 0.01
MASTER_ID = 127
GEOMETRY = DriveGeometry(0.17, 0.17, 0.55, 20.0, 4096, right_inverted=True)


def drive_config(node_id: int, name: str, mode: Mode = Mode.CYCLIC_SYNC_VELOCITY,
                 counts: int = 4096) -> DriveConfig:
    return DriveConfig(node_id=node_id, name=name, mode=mode, master_node_id=MASTER_ID,
                       master_heartbeat_timeout_ms=200, heartbeat_period_ms=50,
                       profile_acceleration_inc_s2=200000, profile_deceleration_inc_s2=200000,
                       quick_stop_deceleration_inc_s2=400000, encoder_counts_per_rev=counts,
                       rpdo_timeout_ms=200)


@dataclass
class Rig:
    master: CanMaster
    sim: SimDrivesHandle
    drives: list[Cia402Drive]
    events: queue.SimpleQueue

    def cycle(self, targets: tuple[int, int] = (0, 0)) -> None:
        for drive, target in zip(self.drives, targets):
            drive.send_setpoint(target)
        self.master.send_sync()
        self.master.tick_heartbeat()  # the heartbeat lives as long as this loop

    def run(self, predicate: Callable[[], bool], targets: tuple[int, int] = (0, 0)) -> bool:
        return wait_until(predicate, tick=lambda: self.cycle(targets))

    def drain(self) -> list:
        out = []
        while not self.events.empty():
            out.append(self.events.get())
        return out


def make_rig(mode: Mode = Mode.CYCLIC_SYNC_VELOCITY, params=None) -> tuple[Rig, str]:
    channel = f'test-can-{uuid.uuid4().hex}'
    sim = start_sim_drives(channel, [1, 2], params=params)
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    master.arm_heartbeat(0.05)
    events: queue.SimpleQueue = queue.SimpleQueue()
    drives = [Cia402Drive(master.network, drive_config(1, 'left', mode), events),
              Cia402Drive(master.network, drive_config(2, 'right', mode), events)]
    return Rig(master, sim, drives, events), channel


@pytest.fixture
def rig():
    made, _ = make_rig(params=[SimDriveParams(), SimDriveParams(mounted_inverted=True)])
    yield made
    made.master.close()
    made.sim.stop()


def enable(rig: Rig) -> None:
    for drive in rig.drives:
        drive.configure()
        drive.request_state(State.OPERATION_ENABLED)
    assert rig.run(lambda: all(d.state is State.OPERATION_ENABLED for d in rig.drives))


@pytest.mark.realtime
def test_boot_to_operation_enabled(rig):
    enable(rig)
    for drive in rig.drives:
        sim = rig.sim.drives[drive.config.node_id]
        assert sim.state is State.OPERATION_ENABLED
        assert sim.nmt_operational
        assert wait_until(lambda: drive.nmt_state == 'OPERATIONAL')
        assert drive.feedback.mode_display == Mode.CYCLIC_SYNC_VELOCITY
        assert sim.node.sdo[0x1016][1].raw == (MASTER_ID << 16) | 200
        assert sim.node.sdo[0x1017].raw == 50
        assert drive.heartbeat_age_s() < 1.0
    kinds = [e.kind for e in rig.drain() if isinstance(e, HeartbeatEvent)]
    assert kinds.count(HeartbeatEventKind.BOOTUP) == 2


@pytest.mark.realtime
def test_setpoints_arrive_in_drive_units(rig):
    enable(rig)
    left, right = GEOMETRY.body_to_wheels(0.5, 0.2)
    targets = (GEOMETRY.wheel_to_drive_velocity('left', left),
               GEOMETRY.wheel_to_drive_velocity('right', right))
    assert targets[0] > 0 > targets[1]  # the right drive is mounted mirrored
    sims = [rig.sim.drives[1], rig.sim.drives[2]]
    assert rig.run(lambda: [s.target_velocity_inc_s for s in sims] == list(targets), targets)
    assert targets[0] == round(left * 20 * 4096 / (2 * math.pi))
    assert rig.run(lambda: abs(sims[0].wheel_speed_rad_s - left) < 1e-3
                   and abs(sims[1].wheel_speed_rad_s - right) < 1e-3, targets)


@pytest.mark.realtime
def test_encoder_odometry_matches_the_simulated_motion(rig):
    enable(rig)
    odom = EncoderOdometry(0.17, 0.17, 0.55)
    last: dict[int, Feedback] = {}
    start_angles = {i: rig.sim.drives[i].wheel_angle_rad for i in (1, 2)}

    def integrate() -> None:
        pairs: dict[int, Feedback] = {}
        for event in rig.drain():
            if isinstance(event, Feedback):
                pairs[event.node_id] = event
                if len(pairs) == 2:
                    if last:
                        d_left = GEOMETRY.drive_to_wheel_angle('left', position_delta_inc(
                            pairs[1].position_inc, last[1].position_inc))
                        d_right = GEOMETRY.drive_to_wheel_angle('right', position_delta_inc(
                            pairs[2].position_inc, last[2].position_inc))
                        odom.update(d_left, d_right, SYNC_PERIOD_S)
                    last.update(pairs)
                    pairs = {}

    rig.drain()
    left, right = GEOMETRY.body_to_wheels(0.4, 0.5)
    targets = (GEOMETRY.wheel_to_drive_velocity('left', left),
               GEOMETRY.wheel_to_drive_velocity('right', right))
    t_end = time.monotonic() + 1.0
    wait_until(lambda: time.monotonic() > t_end, tick=lambda: (rig.cycle(targets), integrate()))
    sims = rig.sim.drives
    assert rig.run(lambda: abs(sims[1].velocity_inc_s) < 0.5 and abs(sims[2].velocity_inc_s) < 0.5)
    for _ in range(3):  # a few more periods at rest so that the last positions are reported
        rig.cycle()
        time.sleep(SYNC_PERIOD_S)
    time.sleep(0.05)
    integrate()
    phi_l = sims[1].wheel_angle_rad - start_angles[1]
    phi_r = sims[2].wheel_angle_rad - start_angles[2]
    assert phi_l > 0.5 and phi_r > 1.0
    theta = (phi_r - phi_l) * 0.17 / 0.55
    resolution = 2 * math.pi / (20 * 4096)  # one increment of wheel angle [rad]
    assert odom.state.theta_rad == pytest.approx(theta, abs=20 * resolution)
    assert odom.state.x_m > 0.2 and odom.state.y_m > 0.0
    travel = 0.5 * (phi_l + phi_r) * 0.17
    chord = math.hypot(odom.state.x_m, odom.state.y_m)
    # C moved on arcs that turned by theta in total, so the chord is below the travel.
    assert chord <= travel + 1e-6
    assert chord > travel * math.sin(theta / 2) / (theta / 2) * 0.95


@pytest.mark.realtime
def test_drive_stops_by_itself_when_the_master_heartbeat_stops(rig):
    enable(rig)
    sims = rig.sim.drives
    targets = (20000, -20000)
    assert rig.run(lambda: abs(sims[1].velocity_inc_s - 20000) < 10, targets)
    rig.master.stop_heartbeat()  # the computer 'crashes': no heartbeat, no SYNC, no RPDO
    assert wait_until(lambda: all(s.heartbeat_lost for s in sims.values()))
    assert wait_until(lambda: all(abs(s.velocity_inc_s) < 1.0 for s in sims.values()))
    assert all(s.state in (State.FAULT_REACTION_ACTIVE, State.FAULT) for s in sims.values())
    assert wait_until(lambda: any(isinstance(e, EmcyEvent) and e.code == EMCY_HEARTBEAT_LOST
                                  for e in rig.drain()))


@pytest.mark.realtime
def test_emcy_is_decoded_and_fault_recovers(rig):
    enable(rig)
    rig.drain()
    rig.sim.drives[2].inject_fault(FaultKind.OVER_CURRENT)
    received: list[EmcyEvent] = []

    def got_emcy() -> bool:
        received.extend(e for e in rig.drain() if isinstance(e, EmcyEvent))
        return bool(received)

    assert wait_until(got_emcy)
    assert received[0].node_id == 2 and received[0].code == 0x2310
    assert received[0].words == 'continuous over-current'
    assert rig.drives[1].last_emcy == received[0]
    assert rig.run(lambda: rig.drives[1].state is State.FAULT)
    # Without a fault reset, a drive in Fault never leaves it.
    for _ in range(5):
        rig.cycle()
    assert rig.sim.drives[2].state is State.FAULT
    rig.drives[1].request_fault_reset()
    assert rig.run(lambda: rig.drives[1].state is State.OPERATION_ENABLED)


@pytest.mark.realtime
def test_persistent_fault_does_not_reset(rig):
    enable(rig)
    rig.sim.drives[1].inject_fault(FaultKind.ENCODER, persistent=True)
    assert rig.run(lambda: rig.drives[0].state is State.FAULT)
    rig.drives[0].request_fault_reset()
    for _ in range(10):
        rig.cycle()
    assert rig.sim.drives[1].state is State.FAULT
    rig.sim.drives[1].clear_fault()
    rig.drives[0].request_fault_reset()
    assert rig.run(lambda: rig.drives[0].state is State.OPERATION_ENABLED)


@pytest.mark.realtime
def test_following_error_trips_when_the_wheel_is_blocked():
    params = [SimDriveParams(following_error_window_inc_s=2000.0,
                             following_error_time_s=0.05)] * 2
    made, _ = make_rig(params=params)
    try:
        enable(made)
        made.sim.drives[1].set_measured_wheel_speed(0.0)  # a platform model holds the wheel
        assert made.run(lambda: made.drives[0].state is State.FAULT, (30000, 0))
        assert 0x8611 in made.sim.drives[1].emcy_sent
        assert made.drives[0].last_emcy.words == 'following error'
    finally:
        made.master.close()
        made.sim.stop()


@pytest.mark.realtime
def test_external_wheel_speed_reaches_the_encoder(rig):
    enable(rig)
    rig.sim.drives[1].set_measured_wheel_speed(1.5)
    expected = GEOMETRY.wheel_to_drive_velocity('left', 1.5)
    before = rig.drives[0].feedback.position_inc
    assert rig.run(lambda: rig.drives[0].feedback.position_inc - before > expected * 0.3)
    assert rig.sim.drives[1].wheel_speed_rad_s == pytest.approx(0.0, abs=1e-6)


@pytest.mark.realtime
@pytest.mark.parametrize('mode', [Mode.PROFILE_VELOCITY, Mode.PROFILE_TORQUE])
def test_profile_modes(mode):
    made, _ = make_rig(mode)
    try:
        enable(made)
        sim = made.sim.drives[1]
        assert made.drives[0].feedback.mode_display == mode
        if mode is Mode.PROFILE_VELOCITY:
            assert made.run(lambda: abs(sim.velocity_inc_s - 50000) < 10, (50000, 0))
        else:
            model = TorqueModel(mass_kg=120.0, yaw_inertia_kg_m2=8.0, motor_rated_torque_nm=2.0)
            left, right = model.wheel_torques_nm(GEOMETRY, 0.5, 0.0)
            permille = model.drive_torque_permille(GEOMETRY, 'left', left)
            assert permille == round(1000 * 0.5 * 120 * 0.5 * 0.17 / 20 / 2.0)
            assert made.run(lambda: sim.target_torque_permille == permille, (permille, 0))
            assert made.run(lambda: sim.velocity_inc_s > 1000, (permille, 0))
    finally:
        made.master.close()
        made.sim.stop()


@pytest.mark.realtime
def test_encoder_resolution_mismatch_fails_configure(rig):
    drive = Cia402Drive(rig.master.network, drive_config(1, 'left', counts=1024))
    rig.master.network.nodes.pop(1, None)
    with pytest.raises(DriveConfigError, match='geometry.encoder_counts_per_rev'):
        drive.configure()


def test_missing_drive_times_out():
    channel = f'test-can-{uuid.uuid4().hex}'
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    try:
        drive = Cia402Drive(master.network, drive_config(9, 'ghost'))
        with pytest.raises(DriveTimeoutError, match='no boot-up'):
            drive.configure(boot_timeout_s=0.2)
    finally:
        master.close()


@pytest.mark.realtime
def test_on_vcan0_when_present():
    try:
        probe = can.Bus(interface='socketcan', channel='vcan0')
    except (OSError, can.CanError, ImportError, ValueError) as err:
        pytest.skip(f'vcan0 cannot be opened: {err}')
    probe.shutdown()
    sim = start_sim_drives('vcan0', [1, 2], interface='socketcan')
    master = CanMaster('socketcan', 'vcan0', 500000, MASTER_ID)
    try:
        master.arm_heartbeat(0.05)
        drives = [Cia402Drive(master.network, drive_config(1, 'left')),
                  Cia402Drive(master.network, drive_config(2, 'right'))]
        made = Rig(master, sim, drives, queue.SimpleQueue())
        enable(made)
    finally:
        master.close()
        sim.stop()


@pytest.mark.realtime
def test_sim_drives_stepped_by_a_platform_model():
    channel = f'test-can-{uuid.uuid4().hex}'
    sim = start_sim_drives(channel, [1, 2], physics_rate_hz=None)
    master = CanMaster('virtual', channel, 500000, MASTER_ID, receive_own_messages=False)
    try:
        master.arm_heartbeat(0.05)
        drives = [Cia402Drive(master.network, drive_config(1, 'left')),
                  Cia402Drive(master.network, drive_config(2, 'right'))]
        made = Rig(master, sim, drives, queue.SimpleQueue())
        for drive in drives:
            drive.configure()
            drive.request_state(State.OPERATION_ENABLED)
        assert made.run(lambda: all(d.state is State.OPERATION_ENABLED for d in drives))
        assert made.run(lambda: sim.drives[1].target_velocity_inc_s == 13038, (13038, 13038))
        start = sim.drives[1].wheel_angle_rad
        for _ in range(200):  # the model owns the clock: 2 s of simulated time
            sim.step(0.01)
        # 13038 inc/s is 1 rad/s of wheel: 2 rad in 2 s, less the lag of the velocity loop.
        assert sim.drives[1].wheel_angle_rad - start == pytest.approx(2.0, abs=0.03)
        assert sim.drives[1].wheel_speed_rad_s == pytest.approx(1.0, abs=1e-3)
    finally:
        master.close()
        sim.stop()


@pytest.mark.realtime
def test_sim_drives_executable_runs_until_sigterm():
    import os
    import signal
    import threading

    from wheelchair_control.can.sim_drives import main as sim_main
    if threading.current_thread() is not threading.main_thread():
        pytest.skip('signals need the main thread')
    channel = f'test-can-{uuid.uuid4().hex}'
    spy = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    seen: set[int] = set()

    def watch() -> None:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and seen != {0x701, 0x702}:
            msg = spy.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id in (0x701, 0x702):
                seen.add(msg.arbitration_id)
        os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, lambda *_: None)  # a kill before main() is ready is harmless
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        assert sim_main(['--interface', 'virtual', '--channel', channel, '--node-ids', '1', '2',
                         '--log-level', 'WARNING']) == 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        watcher.join(timeout=WAIT_S)
        spy.shutdown()
    assert seen == {0x701, 0x702}  # both drives sent their boot-up frames
