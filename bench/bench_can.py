"""
Benchmark of the CAN bridge: command and feedback latency, and CPU use at a 100 Hz SYNC.

Run: ``.venv/bin/python bench/bench_can.py [--seconds 10]`` (or ``make bench``).  Everything runs
in this process on python-can's ``virtual`` bus: two simulated drives, the ``can_bridge`` node on
a real rclpy executor, a probe publishing ``accel_cmd`` at 50 Hz.  Each figure is set against a
baseline measured in the same run, because these machines are shared:

- ``accel_cmd`` received (the bridge's subscription callback) -> RPDO frame on the bus (the
  frame's send timestamp), p50 / p99;
- TPDO frame on the bus (its send timestamp) -> ``odom`` published, p50 / p99;
  baseline of both: one bare python-can hop, frame send -> a ``can.Notifier`` listener;
- CPU of the bridge's threads (executor, SYNC loop with the heartbeat, canopen notifier, DDS)
  in % of one core, against a bare python-can master doing the same frames (2 RPDOs + SYNC at
  100 Hz, a heartbeat every 50 ms, TPDOs received and decoded) with the same simulated drives.
  The drives' own threads are excluded.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import struct
import threading
import time
from typing import Any
import uuid

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))

import can  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from wheelchair_control.can.bridge_params import bridge_config  # noqa: E402
from wheelchair_control.can.cia402 import State  # noqa: E402
from wheelchair_control.can.drive import Cia402Drive, Feedback  # noqa: E402
from wheelchair_control.can.master import CanMaster  # noqa: E402
from wheelchair_control.can.sim_drive import SimDriveParams  # noqa: E402
from wheelchair_control.can.sim_drives import start_sim_drives  # noqa: E402
from wheelchair_control.nodes.can_bridge import CanBridge  # noqa: E402

#: Command rate of the probe [Hz] and SYNC rate of the bridge [Hz].
COMMAND_RATE_HZ = 50.0
SYNC_RATE_HZ = 100.0
#: Longest wait for the drives to be enabled [s].
ENABLE_TIMEOUT_S = 10.0
CLOCK_TICKS_S = os.sysconf('SC_CLK_TCK')


def thread_cpu_s(tids: set[int]) -> float:
    """Return the user + system CPU time of the given threads of this process [s]."""
    total = 0
    for tid in tids:
        try:
            with open(f'/proc/self/task/{tid}/stat', encoding='ascii') as stat:
                fields = stat.read().rsplit(')', 1)[1].split()
        except OSError:
            continue  # the thread ended
        total += int(fields[11]) + int(fields[12])
    return total / CLOCK_TICKS_S


def all_tids() -> set[int]:
    return {int(t) for t in os.listdir('/proc/self/task')}


def drive_heartbeat_tids() -> set[int]:
    """Return the threads of the simulated drives' heartbeat producers (re-made at each boot)."""
    return {t.native_id for t in threading.enumerate()
            if t.name.startswith('Cyclic send task for 0x70') and t.native_id is not None
            and not t.name.endswith('0x77F')}


def percentiles_ms(samples: list[float]) -> tuple[float, float]:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))]
    return statistics.median(ordered) * 1e3, p99 * 1e3


class HopListener(can.Listener):
    """Baseline: time from a frame's send timestamp to a Notifier listener [s]."""

    def __init__(self) -> None:
        self.latencies_s: list[float] = []

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in (0x181, 0x182):
            self.latencies_s.append(time.time() - msg.timestamp)


class RpdoSpy(can.Listener):
    """Every RPDO1 of the left drive: (send timestamp, target)."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, int]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == 0x201 and len(msg.data) == 6:
            with self.lock:
                self.frames.append((msg.timestamp, struct.unpack('<Hi', bytes(msg.data))[1]))


class InstrumentedBridge(CanBridge):
    """The bridge, recording when commands arrive and when odometry leaves (bench only)."""

    def __init__(self, **kwargs: Any) -> None:
        self.commands: list[tuple[float, int, int]] = []  # (received wall s, before, after)
        self.odom_latencies_s: list[float] = []
        self._frame_s: dict[int, float] = {}
        super().__init__(**kwargs)

    def _on_accel_cmd(self, msg: AccelStamped) -> None:
        received = time.time()
        before = self.core.drive_targets()[0] if self.core else 0
        super()._on_accel_cmd(msg)
        after = self.core.drive_targets()[0] if self.core else 0
        self.commands.append((received, before, after))

    def _on_event(self, event: Any) -> None:
        published = self.odom_published
        if isinstance(event, Feedback):
            self._frame_s[event.node_id] = event.bus_timestamp_s
        super()._on_event(event)
        if self.odom_published != published:
            self.odom_latencies_s.append(time.time() - max(self._frame_s.values()))


def command_latencies_s(bridge: InstrumentedBridge, spy: RpdoSpy) -> list[float]:
    """Pair each target-changing command with the first RPDO frame that carries its target."""
    with spy.lock:
        frames = list(spy.frames)
    out = []
    for received, before, after in bridge.commands:
        if after == before:
            continue
        for stamp, target in frames:
            if stamp >= received and target == after:
                out.append(stamp - received)
                break
    return out


def run_bridge(seconds: float) -> dict[str, Any]:
    channel = f'bench-can-{uuid.uuid4().hex}'
    hop = HopListener()
    spy = RpdoSpy()
    spy_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    spy_notifier = can.Notifier(spy_bus, [hop, spy], timeout=0.1)
    sim = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                    SimDriveParams(mounted_inverted=True)])
    excluded = all_tids()
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    bridge = InstrumentedBridge(context=context, parameter_overrides=[
        Parameter('autostart', value=True), Parameter('can.interface', value='virtual'),
        Parameter('can.channel', value=channel), Parameter('drives.right.inverted', value=True),
        Parameter('can.sync_rate_hz', value=SYNC_RATE_HZ),
        Parameter('limits.linear.x.max_velocity', value=10.0),
        Parameter('limits.wheel.max_velocity', value=200.0)])
    probe = rclpy.create_node('bench_probe', context=context)
    publisher = probe.create_publisher(AccelStamped, 'accel_cmd', 10)
    executor.add_node(bridge)
    spinner = threading.Thread(target=executor.spin, name='bench-executor', daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + ENABLE_TIMEOUT_S
        while not all(d.state is State.OPERATION_ENABLED for d in sim.drives.values()):
            if time.monotonic() > deadline:
                raise RuntimeError(f'drives not enabled: {bridge.fault_reason}')
            time.sleep(0.01)
        bridge_tids = all_tids() - excluded - drive_heartbeat_tids() - {threading.get_native_id()}
        cpu0, wall0 = thread_cpu_s(bridge_tids), time.monotonic()
        syncs0 = bridge.master.frames_sent + bridge.core.counters['rpdos_sent']
        hop.latencies_s.clear()
        period = 1.0 / COMMAND_RATE_HZ
        next_t = time.monotonic()
        sign = 1.0
        end = wall0 + seconds
        while time.monotonic() < end:
            msg = AccelStamped()
            msg.header.stamp = probe.get_clock().now().to_msg()
            # Accelerate and brake in turns, so that each command changes the wheel target.
            # (between 0.5 m/s and 1.0 m/s, under the 1.2 m/s limit)
            if bridge.core.setpoint.v_m_s > 1.0:
                sign = -1.0
            elif bridge.core.setpoint.v_m_s < 0.5:
                sign = 1.0
            msg.accel.linear.x = 0.8 * sign
            publisher.publish(msg)
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        wall = time.monotonic() - wall0
        cpu = thread_cpu_s(bridge_tids) - cpu0
        frames_per_s = (bridge.master.frames_sent + bridge.core.counters['rpdos_sent']
                        - syncs0) / wall
        result = {
            'command_s': command_latencies_s(bridge, spy),
            'odom_s': list(bridge.odom_latencies_s),
            'hop_s': list(hop.latencies_s),
            'cpu_pct': 100.0 * cpu / wall,
            'frames_per_s': frames_per_s,
            'fault': bridge.fault_reason,
        }
    finally:
        executor.shutdown(timeout_sec=1.0)
        bridge.destroy_node()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=2.0)
        sim.stop()
        spy_notifier.stop()
        spy_bus.shutdown()
    return result


class BareMaster(can.Listener):
    """Baseline master: raw python-can frames, the same traffic as the bridge."""

    def __init__(self) -> None:
        self.received = 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in (0x181, 0x182):
            struct.unpack_from('<Hi', bytes(msg.data))
            self.received += 1


def run_bare_master(seconds: float) -> dict[str, Any]:
    channel = f'bench-can-{uuid.uuid4().hex}'
    sim = start_sim_drives(channel, [1, 2])
    # Configure the drives with the real driver, then drop it: only the raw loop is measured.
    config = bridge_config({})
    setup = CanMaster('virtual', channel, 500000, 127, receive_own_messages=False)
    for drive_config in (config.left, config.right):
        Cia402Drive(setup.network, drive_config).configure()
    setup.close()
    excluded = all_tids()
    bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    master = BareMaster()
    notifier = can.Notifier(bus, [master], timeout=0.1)
    stop = threading.Event()

    def loop() -> None:
        controlwords = [0x06, 0x07, 0x0F]
        tick = 0
        period = 1.0 / SYNC_RATE_HZ
        next_t = time.monotonic()
        while not stop.is_set():
            cw = controlwords[min(tick, 2)]
            for node_id in (1, 2):
                bus.send(can.Message(arbitration_id=0x200 + node_id, is_extended_id=False,
                                     data=struct.pack('<Hi', cw, 1000 * tick % 50000)))
            bus.send(can.Message(arbitration_id=0x80, is_extended_id=False, data=b''))
            if tick % 5 == 0:  # the master heartbeat every 50 ms, from the loop as the bridge
                bus.send(can.Message(arbitration_id=0x77F, is_extended_id=False, data=[5]))
            tick += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    thread = threading.Thread(target=loop, name='bare-master', daemon=True)
    thread.start()
    time.sleep(0.5)
    tids = all_tids() - excluded - drive_heartbeat_tids() - {threading.get_native_id()}
    cpu0, wall0, received0 = thread_cpu_s(tids), time.monotonic(), master.received
    time.sleep(seconds)
    wall = time.monotonic() - wall0
    cpu = thread_cpu_s(tids) - cpu0
    received = (master.received - received0) / wall
    stop.set()
    thread.join(timeout=2.0)
    notifier.stop()
    bus.shutdown()
    sim.stop()
    return {'cpu_pct': 100.0 * cpu / wall, 'tpdo_per_s': received}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--seconds', type=float, default=10.0, help='measurement time [s]')
    args = parser.parse_args()
    bare = run_bare_master(args.seconds)
    bridge = run_bridge(args.seconds)
    if bridge['fault']:
        print(f'warning: the bridge reported a fault during the run: {bridge["fault"]}')
    hop50, hop99 = percentiles_ms(bridge['hop_s'])
    cmd50, cmd99 = percentiles_ms(bridge['command_s'])
    odo50, odo99 = percentiles_ms(bridge['odom_s'])
    print(f'{args.seconds:g} s at {SYNC_RATE_HZ:g} Hz SYNC, two simulated drives, '
          f'accel_cmd at {COMMAND_RATE_HZ:g} Hz; {len(bridge["command_s"])} command and '
          f'{len(bridge["odom_s"])} odometry samples; bridge sent '
          f'{bridge["frames_per_s"]:.0f} frames/s\n')
    print('| measure | bridge | baseline | ratio |')
    print('|---|---|---|---|')
    print(f'| accel_cmd received -> RPDO on the bus, p50 / p99 [ms] | {cmd50:.3f} / {cmd99:.3f} '
          f'| {hop50:.3f} / {hop99:.3f} (one python-can hop) | {cmd50 / hop50:.1f} / '
          f'{cmd99 / hop99:.1f} |')
    print(f'| TPDO on the bus -> odom published, p50 / p99 [ms] | {odo50:.3f} / {odo99:.3f} '
          f'| {hop50:.3f} / {hop99:.3f} (one python-can hop) | {odo50 / hop50:.1f} / '
          f'{odo99 / hop99:.1f} |')
    print(f'| CPU [% of one core] | {bridge["cpu_pct"]:.1f} | {bare["cpu_pct"]:.1f} '
          f'(bare python-can master, {bare["tpdo_per_s"]:.0f} TPDO/s) | '
          f'{bridge["cpu_pct"] / max(bare["cpu_pct"], 1e-3):.1f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
