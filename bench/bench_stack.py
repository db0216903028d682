"""
CPU of the chair stack (controller, can_bridge, trajectory_publisher) against bare relays.

Usage::

    .venv/bin/python bench/bench_stack.py [--seconds 10] [--windows 3]
                                          [--variants relays,processes,one_process]
                                          [--reference-rate-hz 100] [--json OUT]

Every variant runs at the same time, each in a namespace of its own, so that all see the same
machine load; CPU is read from ``/proc`` over the same windows (median of ``--windows``):

- ``relays`` (the baseline): three bare rclpy nodes with the chair's topics and rates, each in
  its own process and spun by ``rclpy.spin``: a trajectory relay (a 100 Hz timer publishing
  ``reference``), a controller relay (``pose``, ``odom``, ``reference`` and ``bridge_state`` in;
  one ``accel_cmd`` with the pose's stamp out per pose) and a bridge relay (``accel_cmd`` in;
  ``odom`` and ``joint_states`` out for each pair of TPDOs, ``bridge_state`` latched) whose CAN
  side is a bare python-can master on the ``virtual`` bus sending what the bridge sends (two
  RPDOs and a SYNC every 10 ms, a heartbeat every 50 ms) to the same simulated drives;
- ``processes``: the installed ``controller`` and ``trajectory_publisher`` executables and the
  ``can_bridge`` node (as its ``main`` runs it) with two simulated CiA 402 drives in its process;
- ``one_process``: the same three nodes in one process on one executor
  (:mod:`wheelchair_control.nodes.chair_stack`).

This process is the localisation: it republishes each variant's ``odom`` as ``pose`` at
100 Hz (the controller steps on each), and times pose -> ``accel_cmd`` (p50 / p99).  The
simulated drives' threads (physics, heartbeat producers, their bus) are not counted: they are
the chair's hardware, not its computer's load.  DDS stays on loopback in a domain of its own.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Sequence
import uuid

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))

import can  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
import numpy as np  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from wheelchair_control.can.bridge_params import bridge_config  # noqa: E402
from wheelchair_control.can.drive import Cia402Drive  # noqa: E402
from wheelchair_control.can.master import CanMaster  # noqa: E402
from wheelchair_control.can.sim_drive import SimDriveParams  # noqa: E402
from wheelchair_control.can.sim_drives import start_sim_drives  # noqa: E402
from wheelchair_control.core.params import params_for_node, write_params_file  # noqa: E402
from wheelchair_control.nodes.common import (EXECUTOR_ENV, latched, make_executor,  # noqa: E402
                                             reliable)
from wheelchair_control.nodes.conversions import quaternion_to_yaw  # noqa: E402

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
RATE_HZ = 100.0
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
#: Wall-time limits [s].
READY_TIMEOUT_S = 60.0
WARMUP_S = 3.0
#: The variants, in the order of the table.
VARIANTS = ('relays', 'processes_rclpy', 'processes', 'one_process')


# -- CPU from /proc ----------------------------------------------------------------------------

def _ticks(path: str) -> int:
    with open(path, encoding='ascii') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of stat)


def cpu_s(pid: int, excluded_tids: Sequence[int] = ()) -> float:
    """Return the CPU time [s] of process ``pid`` (its dead threads too) less ``excluded_tids``."""
    total = _ticks(f'/proc/{pid}/stat')
    for tid in excluded_tids:
        try:
            total -= _ticks(f'/proc/{pid}/task/{tid}/stat')
        except FileNotFoundError:
            pass
    return total / CLOCK_TICKS


def own_tids() -> set[int]:
    return {int(t) for t in os.listdir('/proc/self/task')}


def drive_tids(started: set[int]) -> list[int]:
    """
    Return the threads of the simulated drives.

    ``started``: those that starting them made; and their heartbeat producers (python-can's
    cyclic tasks, re-made at each boot).
    """
    beat = {t.native_id for t in threading.enumerate()
            if t.name.startswith('Cyclic send task for 0x70') and not t.name.endswith('0x77F')}
    return sorted(started | {t for t in beat if t is not None})


def announce(**fields: Any) -> None:
    """Tell the bench (stdout, one JSON line) that this role is ready, and its threads' names."""
    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    print('READY ' + json.dumps({**fields, 'threads': names}), flush=True)


# -- the relays (the baseline) -----------------------------------------------------------------

class TrajectoryRelay(Node):
    """A timer at the reference rate publishing ``reference``."""

    def __init__(self, rate_hz: float) -> None:
        super().__init__('trajectory_publisher')
        self._pub = self.create_publisher(Odometry, 'reference', reliable(10))
        self.create_timer(1.0 / rate_hz, self._tick)

    def _tick(self) -> None:
        msg = Odometry()
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(msg)


class ControllerRelay(Node):
    """``pose``, ``odom``, ``reference``, ``bridge_state`` in; one ``accel_cmd`` per pose."""

    def __init__(self) -> None:
        super().__init__('controller')
        qos = reliable(10)
        self._pub = self.create_publisher(AccelStamped, 'accel_cmd', qos)
        for topic in ('odom', 'reference'):
            self.create_subscription(Odometry, topic, lambda msg: None, qos)
        self.create_subscription(String, 'bridge_state', lambda msg: None, latched())
        self.create_subscription(Odometry, 'pose', self._on_pose, qos)

    def _on_pose(self, msg: Odometry) -> None:
        out = AccelStamped()
        out.header = msg.header
        self._pub.publish(out)


class BareCanMaster(can.Listener):
    """The bridge's frames without canopen: RPDOs + SYNC each period, TPDO pairs decoded."""

    def __init__(self, bus: can.BusABC, on_pair) -> None:
        self._bus = bus
        self._on_pair = on_pair
        self._seen: set[int] = set()
        self.target = 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in (0x181, 0x182):
            struct.unpack_from('<Hi', bytes(msg.data))
            self._seen.add(msg.arbitration_id)
            if len(self._seen) == 2:
                self._seen.clear()
                self._on_pair()

    def loop(self, stop: threading.Event) -> None:
        period = 1.0 / RATE_HZ
        next_t = time.monotonic()
        tick = 0
        while not stop.is_set():
            for node_id in (1, 2):
                self._bus.send(can.Message(arbitration_id=0x200 + node_id, is_extended_id=False,
                                           data=struct.pack('<Hi', 0x0F, self.target)))
            self._bus.send(can.Message(arbitration_id=0x80, is_extended_id=False, data=b''))
            if tick % 5 == 0:
                self._bus.send(can.Message(arbitration_id=0x77F, is_extended_id=False,
                                           data=b'\x05'))
            tick += 1
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))


class BridgeRelay(Node):
    """``accel_cmd`` in; ``odom`` and ``joint_states`` out per TPDO pair of a bare master."""

    def __init__(self) -> None:
        super().__init__('can_bridge')
        self._odom = self.create_publisher(Odometry, 'odom', 10)
        self._joints = self.create_publisher(JointState, 'joint_states', 10)
        self.create_publisher(String, 'bridge_state', latched()).publish(String(data='enabled'))
        self.master: BareCanMaster | None = None
        self.create_subscription(AccelStamped, 'accel_cmd', self._on_accel_cmd, 10)

    def _on_accel_cmd(self, msg: AccelStamped) -> None:
        if self.master is not None:
            self.master.target = int(1000 * msg.accel.linear.x)

    def on_pair(self) -> None:
        if not self.context.ok():
            return
        stamp = self.get_clock().now().to_msg()
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = 'odom'
        odom.child_frame_id = 'base_link'
        self._odom.publish(odom)
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = ['left_wheel_joint', 'right_wheel_joint']
        joints.position = [0.0, 0.0]
        joints.velocity = [0.0, 0.0]
        joints.effort = [0.0, 0.0]
        self._joints.publish(joints)


def _spin_relay(node_factory, args: Sequence[str], setup=None) -> int:
    """Spin a relay with ``rclpy.spin`` until SIGINT; ``setup(node)`` returns its clean-up."""
    rclpy.init(args=list(args))
    node = None
    cleanup = None
    try:
        node = node_factory()
        if setup is not None:
            cleanup = setup(node)
        else:
            announce(excluded_tids=[])
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if cleanup is not None:
            cleanup()
    return 0


def _bridge_relay_setup(node: BridgeRelay):
    """Start the simulated drives and the bare master of the bridge relay; return the stop."""
    channel = f'bench-stack-{uuid.uuid4().hex}'
    before = own_tids()
    sim = start_sim_drives(channel, [1, 2])
    started = own_tids() - before
    config = bridge_config({})
    setup = CanMaster('virtual', channel, 500000, 127, receive_own_messages=False)
    for drive_config in (config.left, config.right):
        Cia402Drive(setup.network, drive_config).configure()
    setup.close()
    excluded = drive_tids(started)
    bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    master = BareCanMaster(bus, node.on_pair)
    node.master = master
    notifier = can.Notifier(bus, [master], timeout=0.1)
    stop = threading.Event()
    thread = threading.Thread(target=master.loop, args=(stop,), daemon=True)
    thread.start()
    announce(excluded_tids=excluded)

    def cleanup() -> None:
        stop.set()
        thread.join(2.0)
        notifier.stop()
        bus.shutdown()
        sim.stop()
    return cleanup


# -- the chair's bridge with simulated drives in its process ----------------------------------

def bridge_overrides(channel: str) -> list[Any]:
    """Return the bridge's parameters on the virtual bus (the rest: ``can_bridge_sim.yaml``)."""
    from rclpy.parameter import Parameter
    return [Parameter('can.interface', value='virtual'), Parameter('can.channel', value=channel),
            Parameter('drives.right.inverted', value=True)]


def start_drives() -> tuple[Any, str, set[int]]:
    """Start two simulated drives on a fresh virtual channel; return them, it, their threads."""
    channel = f'bench-stack-{uuid.uuid4().hex}'
    before = own_tids()
    sim = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                    SimDriveParams(mounted_inverted=True)])
    return sim, channel, own_tids() - before


def wait_enabled(sim: Any, bridge: Any) -> None:
    from wheelchair_control.can.cia402 import State
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not all(d.state is State.OPERATION_ENABLED for d in sim.drives.values()):
        if time.monotonic() > deadline:
            raise RuntimeError(f'drives not enabled: {bridge.fault_reason}')
        time.sleep(0.01)


def run_bridge(args: Sequence[str]) -> int:
    """Run the ``can_bridge`` node as its ``main`` does, with simulated drives beside it."""
    from wheelchair_control.nodes.can_bridge import CanBridge
    sim, channel, started = start_drives()
    rclpy.init(args=list(args))
    node = None
    try:
        node = CanBridge(parameter_overrides=bridge_overrides(channel))
        if os.environ.get(EXECUTOR_ENV) == 'rclpy':
            from rclpy.executors import MultiThreadedExecutor
            executor = MultiThreadedExecutor()  # what can_bridge's main ran before issue 11
        else:
            executor = make_executor()
        executor.add_node(node)
        ready = threading.Thread(target=lambda: (wait_enabled(sim, node),
                                                 announce(excluded_tids=drive_tids(started))),
                                 daemon=True)
        ready.start()
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        sim.stop()
    return 0


# -- the bench ---------------------------------------------------------------------------------

class Role:
    """A process of a variant; ``ready`` once it announced itself (and its excluded threads)."""

    def __init__(self, variant: str, name: str, cmd: list[str], announces: bool,
                 env: dict[str, str] | None = None) -> None:
        self.variant, self.name = variant, name
        self.process = subprocess.Popen(cmd, env={**os.environ, **(env or {})},
                                        stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
        self.excluded: list[int] = []
        self.thread_names: dict[int, str] = {}
        self.ready = not announces
        self.output: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            if line.startswith('READY '):
                fields = json.loads(line[6:])
                self.excluded = fields['excluded_tids']
                self.thread_names = {int(k): v for k, v in fields['threads'].items()}
                self.ready = True
            else:
                self.output.append(line)

    def cpu_s(self) -> float:
        return cpu_s(self.process.pid, self.excluded)

    def thread_cpu_s(self) -> dict[str, float]:
        """Return the CPU time [s] of each thread now alive, by name (``comm`` for DDS's)."""
        out: dict[str, float] = {}
        for tid in os.listdir(f'/proc/{self.process.pid}/task'):
            try:
                ticks = _ticks(f'/proc/{self.process.pid}/task/{tid}/stat')
                with open(f'/proc/{self.process.pid}/task/{tid}/comm', encoding='ascii') as f:
                    comm = f.read().strip()
            except FileNotFoundError:
                continue
            if int(tid) in self.excluded:
                continue
            name = self.thread_names.get(int(tid), comm)
            name = 'dds' if comm.startswith('dds.') else name
            out[name] = out.get(name, 0.0) + ticks / CLOCK_TICKS
        return out

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)


#: The params file of each chair node, and what the bench sets on top.
NODE_FILES = {'controller': 'controller_chair.yaml',
              'trajectory_publisher': 'trajectory_publisher_chair.yaml',
              'can_bridge': 'can_bridge_sim.yaml'}


#: The bench's settings of the chair nodes (main() sets them from the command line).
SETTINGS: dict[str, Any] = {'debug_topics_every': None, 'profile': None}


def node_values(reference_rate_hz: float) -> dict[str, dict[str, Any]]:
    """Return the parameters of each chair node: its params file, then the bench's changes."""
    # control_period_s stays the chair's 0.1 s: a step per pose; its timer only checks timeouts
    controller: dict[str, Any] = {}
    if SETTINGS['debug_topics_every'] is not None:
        controller['debug_topics_every'] = SETTINGS['debug_topics_every']
    changes: dict[str, dict[str, Any]] = {
        'controller': controller,
        'trajectory_publisher': {'wait_for_start': True,
                                 'publish_rate_hz': float(reference_rate_hz),
                                 'trajectory.length_m': 1000.0},
        'can_bridge': {'autostart': True},
    }
    return {node: {**params_for_node([CONFIG / name], node), **changes[node]}
            for node, name in NODE_FILES.items()}


def params_file(directory: Path, variant: str, node: str, values: dict[str, Any]) -> list[str]:
    """Write ``values`` for ``/<variant>/<node>`` (a key a namespaced node matches)."""
    path = directory / f'{variant}_{node}.yaml'
    write_params_file(path, {f'/{variant}/{node}': values})
    return ['--params-file', str(path)]


def _python(variant: str, name: str) -> list[str]:
    """Return the interpreter command of a role, under cProfile with ``--profile DIR``."""
    if SETTINGS['profile'] is None:
        return [sys.executable]
    return [sys.executable, '-m', 'cProfile', '-o',
            str(Path(SETTINGS['profile']) / f'{variant}_{name}.prof')]


def start_variant(variant: str, reference_rate_hz: float, directory: Path) -> list[Role]:
    def me(name: str) -> list[str]:
        return _python(variant, name) + [str(Path(__file__).resolve())]
    flags = ([] if SETTINGS['debug_topics_every'] is None
             else ['--debug-topics-every', str(SETTINGS['debug_topics_every'])])
    ns = ['-r', f'__ns:=/{variant}']
    values = node_values(reference_rate_hz)
    args = {node: params_file(directory, variant, node, v) for node, v in values.items()}
    rate = ['--reference-rate-hz', str(reference_rate_hz)]
    if variant == 'relays':
        return [Role(variant, 'trajectory_publisher', me('trajectory_publisher')
                     + ['--role', 'relay_trajectory'] + rate + ['--ros-args'] + ns, True),
                Role(variant, 'controller', me('controller')
                     + ['--role', 'relay_controller', '--ros-args'] + ns, True),
                Role(variant, 'can_bridge', me('can_bridge')
                     + ['--role', 'relay_bridge', '--ros-args'] + ns, True)]
    if variant in ('processes', 'processes_rclpy'):
        env = {EXECUTOR_ENV: 'rclpy' if variant == 'processes_rclpy' else 'lean'}
        return [Role(variant, 'trajectory_publisher',
                     _python(variant, 'trajectory_publisher')
                     + [str(BIN / 'trajectory_publisher'), '--ros-args'] + ns
                     + args['trajectory_publisher'], False, env),
                Role(variant, 'controller', _python(variant, 'controller')
                     + [str(BIN / 'controller'), '--ros-args'] + ns + args['controller'],
                     False, env),
                Role(variant, 'can_bridge', _python(variant, 'can_bridge')
                     + [str(Path(__file__).resolve()), '--role', 'bridge', '--ros-args'] + ns
                     + args['can_bridge'], True, env)]
    if variant == 'one_process':
        return [Role(variant, 'stack', me('stack') + ['--role', 'one_process'] + rate + flags
                     + ['--ros-args'] + ns, True)]
    raise ValueError(f'unknown variant {variant!r}')


class Localisation(Node):
    """Republishes each variant's ``odom`` as ``pose`` at 100 Hz and times the commands."""

    def __init__(self, variants: Sequence[str]) -> None:
        super().__init__('bench_localisation')
        qos = reliable(10)
        self.variants = list(variants)
        self.latest: dict[str, Odometry | None] = dict.fromkeys(variants)
        self.pose_pubs = {v: self.create_publisher(Odometry, f'/{v}/pose', qos)
                          for v in variants}
        self.sent: dict[tuple[str, int], int] = {}
        self.latency_ns: dict[str, list[int]] = {v: [] for v in variants}
        self.commands = dict.fromkeys(variants, 0)
        self.measure = False
        self.diagnostics: dict[str, str] = {}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, qos)
        for v in variants:
            self.create_subscription(Odometry, f'/{v}/odom', self._odom(v), qos)
            self.create_subscription(AccelStamped, f'/{v}/accel_cmd', self._accel(v), qos)
        self.create_timer(1.0 / RATE_HZ, self._tick)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(('tracking', 'bridge')):
                self.diagnostics[status.hardware_id or status.name] = status.message

    def _odom(self, variant: str):
        def receive(msg: Odometry) -> None:
            self.latest[variant] = msg
        return receive

    def _accel(self, variant: str):
        def receive(msg: AccelStamped) -> None:
            now = time.perf_counter_ns()
            self.commands[variant] += 1
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            sent = self.sent.pop((variant, stamp), None)
            if sent is not None and self.measure:
                self.latency_ns[variant].append(now - sent)
        return receive

    def _tick(self) -> None:
        stamp = self.get_clock().now().to_msg()
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        for v in self.variants:
            odom = self.latest[v]
            pose = Odometry()
            if odom is not None:
                pose.pose = odom.pose
            else:
                pose.pose.pose.orientation.w = 1.0
            pose.header.stamp = stamp
            pose.header.frame_id = 'odom'
            pose.child_frame_id = 'base_link'
            self.sent[(v, stamp_ns)] = time.perf_counter_ns()
            self.pose_pubs[v].publish(pose)
        if len(self.sent) > 10_000:
            self.sent.clear()


class ChairStarter:
    """Enables a variant's bridge, then starts its trajectory; again if nothing moves."""

    def __init__(self, node: Localisation, variant: str) -> None:
        self.node = node
        self.state = ''
        node.create_subscription(String, f'/{variant}/bridge_state', self._on_state, latched())
        self.bridge = node.create_client(Trigger, f'/{variant}/can_bridge/enable')
        self.controller = node.create_client(SetBool, f'/{variant}/controller/enable')
        self.start = node.create_client(Trigger, f'/{variant}/trajectory_publisher/start')
        self.reset = node.create_client(Trigger, f'/{variant}/trajectory_publisher/reset')
        self.params = node.create_client(SetParameters,
                                         f'/{variant}/trajectory_publisher/set_parameters')
        self.variant = variant
        self.started = 0

    def _on_state(self, msg: String) -> None:
        self.state = msg.data

    def step(self) -> None:
        """Take the next start-up action: called each second while the commands do not flow."""
        clients = (self.bridge, self.controller, self.start, self.reset, self.params)
        if not all(c.service_is_ready() for c in clients):
            return
        if self.state != 'enabled':
            self.bridge.call_async(Trigger.Request())
        elif self.started == 0:
            self.controller.call_async(SetBool.Request(data=True))
            self.start.call_async(Trigger.Request())
            self.started = 1
        elif self.started >= 3:
            # started, but nothing moves (a stall on this loaded machine stopped it): the
            # trajectory again from where the chair stands
            odom = self.node.latest[self.variant]
            if odom is not None:
                p = odom.pose.pose.position
                yaw = quaternion_to_yaw(odom.pose.pose.orientation)
                start = Parameter('trajectory.start_pose', value=[p.x, p.y, yaw])
                self.params.call_async(SetParameters.Request(
                    parameters=[start.to_parameter_msg()]))
            self.started = -1
        elif self.started == -1:
            self.reset.call_async(Trigger.Request())
            self.started = 0
        else:
            self.started += 1


def _spin_for(executor, seconds: float, done=lambda: False) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not done():
        executor.spin_once(timeout_sec=0.005)


def measure(variants: Sequence[str], seconds: float, windows: int,
            reference_rate_hz: float) -> dict[str, Any]:
    directory = Path(tempfile.mkdtemp(prefix='bench-stack-'))
    roles = [r for v in variants for r in start_variant(v, reference_rate_hz, directory)]
    rclpy.init()
    loc = Localisation(variants)
    executor = SingleThreadedExecutor()
    executor.add_node(loc)
    # as on the chair: the bridge enabled (its watchdog stops wheels nobody commands), then the
    # trajectory started (wait_for_start), so that it starts where the chair stands
    starters = {v: ChairStarter(loc, v) for v in variants if v != 'relays'}
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        flowing: set[str] = set()
        while flowing != set(variants) or not all(r.ready for r in roles):
            if time.monotonic() > deadline or any(r.process.poll() is not None for r in roles):
                raise RuntimeError('not ready: ' + '; '.join(
                    f'{r.variant}/{r.name} ready={r.ready} rc={r.process.poll()} '
                    f'{"".join(r.output[-5:])}' for r in roles)
                    + f' commands={loc.commands} diagnostics={loc.diagnostics}')
            before = dict(loc.commands)
            _spin_for(executor, 1.0)
            flowing = {v for v in variants if loc.commands[v] - before[v] > 0.5 * RATE_HZ}
            for v, starter in starters.items():
                if v not in flowing and all(r.ready for r in roles if r.variant == v):
                    starter.step()
        _spin_for(executor, WARMUP_S)
        # a window counts for a variant only if its commands flowed all through it (this
        # shared machine stalls now and then; a stalled variant is started again meanwhile)
        valid: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
        attempts = 0
        loc.measure = True
        while min(len(w) for w in valid.values()) < windows and attempts < 3 * windows:
            attempts += 1
            cpu0 = {id(r): r.cpu_s() for r in roles}
            threads0 = {id(r): r.thread_cpu_s() for r in roles}
            commands0 = dict(loc.commands)
            for v in variants:
                loc.latency_ns[v] = []
            flowed = set(variants)
            wall0 = time.monotonic()
            while time.monotonic() - wall0 < seconds:
                before = dict(loc.commands)
                _spin_for(executor, 1.0)
                for v in variants:
                    if loc.commands[v] - before[v] < 0.9 * RATE_HZ:
                        flowed.discard(v)
                        if v in starters:
                            starters[v].step()
            wall = time.monotonic() - wall0
            for v in flowed:
                if len(valid[v]) < windows:
                    valid[v].append({
                        'cpu_pct': {r.name: 100.0 * (r.cpu_s() - cpu0[id(r)]) / wall
                                    for r in roles if r.variant == v},
                        'commands_per_s': (loc.commands[v] - commands0[v]) / wall,
                        'threads_pct': {f'{r.name}/{t}': 100.0 * (c - threads0[id(r)].get(t, 0.0))
                                        / wall for r in roles if r.variant == v
                                        for t, c in r.thread_cpu_s().items()},
                        'latency_ns': list(loc.latency_ns[v])})
        load = os.getloadavg()
    finally:
        executor.shutdown()
        loc.destroy_node()
        rclpy.try_shutdown()
        for r in roles:
            r.stop()
        shutil.rmtree(directory, ignore_errors=True)
    figures: dict[str, Any] = {'loadavg': load, 'attempts': attempts, 'variants': {}}
    for v in variants:
        got = valid[v]
        if not got:
            figures['variants'][v] = {'windows': 0}
            continue
        names = list(got[0]['cpu_pct'])
        lat = np.array([x for w in got for x in w['latency_ns']], dtype=float) / 1e6
        figures['variants'][v] = {
            'windows': len(got),
            'cpu_pct': {n: float(np.median([w['cpu_pct'][n] for w in got])) for n in names},
            'total_pct': float(np.median([sum(w['cpu_pct'].values()) for w in got])),
            'per_window_total_pct': [sum(w['cpu_pct'].values()) for w in got],
            'commands_per_s': float(np.median([w['commands_per_s'] for w in got])),
            'threads_pct': {t: float(np.median([w['threads_pct'].get(t, 0.0) for w in got]))
                            for t in got[0]['threads_pct']},
            'latency_ms': {'samples': int(lat.size),
                           'p50': float(np.percentile(lat, 50)) if lat.size else None,
                           'p99': float(np.percentile(lat, 99)) if lat.size else None}}
    return figures


def table(figures: dict[str, Any], seconds: float, windows: int) -> str:
    variants = figures['variants']
    base = variants.get('relays') if variants.get('relays', {}).get('windows') else None
    lines = [f'CPU [% of one core], median of the windows of {seconds:g} s in which the '
             f'variant\'s commands flowed (of {figures["attempts"]}), all variants at once '
             f'(load average {figures["loadavg"][0]:.2f} at the end, '
             f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]})', '',
             '| variant | windows | trajectory_publisher | controller | can_bridge | '
             'whole stack | accel_cmd/s | pose -> accel_cmd p50 / p99 [ms] |',
             '|---|---:|---:|---:|---:|---:|---:|---:|']
    for v, f in variants.items():
        if not f['windows']:
            lines.append(f'| {v} | 0 | | | | | | (stalled in every window) |')
            continue
        cpu = f['cpu_pct']

        def cell(name: str) -> str:
            if name not in cpu:
                return '(in one process)'
            text = f'{cpu[name]:.1f}'
            if base is not None and v != 'relays':
                text += f' ({cpu[name] / max(base["cpu_pct"][name], 1e-3):.2f}x)'
            return text
        total = f'{f["total_pct"]:.1f}'
        if base is not None and v != 'relays':
            total += f' ({f["total_pct"] / max(base["total_pct"], 1e-3):.2f}x)'
        lat = f['latency_ms']
        latency = (f'{lat["p50"]:.2f} / {lat["p99"]:.2f}' if lat['p50'] is not None else '-')
        lines.append(f'| {v} | {f["windows"]} | {cell("trajectory_publisher")} | '
                     f'{cell("controller")} | {cell("can_bridge")} | {total} | '
                     f'{f["commands_per_s"]:.0f} | {latency} |')
    return '\n'.join(lines)


def run_one_process(args: Sequence[str], reference_rate_hz: float) -> int:
    """Run the three chair nodes in one process on one executor (``nodes.chair_stack``)."""
    from wheelchair_control.nodes import chair_stack
    sim, channel, started = start_drives()
    values = node_values(reference_rate_hz)
    values['can_bridge'].update({p.name: p.value for p in bridge_overrides(channel)})

    def on_ready(stack: Any) -> None:
        wait_enabled(sim, stack.bridge)
        announce(excluded_tids=drive_tids(started))
    try:
        return chair_stack.run(['bench_stack'] + list(args), overrides=values,
                               on_ready=lambda stack: threading.Thread(
                                   target=on_ready, args=(stack,), daemon=True).start())
    finally:
        sim.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the bench, or (``--role``) one process of it."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    own = argv[:len(argv) - len(ros_args)]
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='length of a window [s]')
    parser.add_argument('--windows', type=int, default=3, help='windows measured')
    parser.add_argument('--variants', default=','.join(VARIANTS),
                        help=f'comma-separated, of {", ".join(VARIANTS)}')
    parser.add_argument('--reference-rate-hz', type=float, default=RATE_HZ,
                        help='rate of the reference [Hz] (the chair config ships 10)')
    parser.add_argument('--debug-topics-every', type=int,
                        help="the controller's debug_topics_every (default: the chair config's)")
    parser.add_argument('--profile', type=Path,
                        help='run the chair nodes under cProfile, their profiles into this '
                             'directory (the CPU figures then include the profiler)')
    parser.add_argument('--json', type=Path, help='write the figures here')
    parser.add_argument('--role', help=argparse.SUPPRESS)
    opts = parser.parse_args(own)
    SETTINGS['debug_topics_every'] = opts.debug_topics_every
    if opts.profile is not None and opts.role is None:
        opts.profile.mkdir(parents=True, exist_ok=True)
        SETTINGS['profile'] = str(opts.profile.resolve())
    if opts.role == 'relay_trajectory':
        return _spin_relay(lambda: TrajectoryRelay(opts.reference_rate_hz), ros_args)
    if opts.role == 'relay_controller':
        return _spin_relay(ControllerRelay, ros_args)
    if opts.role == 'relay_bridge':
        return _spin_relay(BridgeRelay, ros_args, _bridge_relay_setup)
    if opts.role == 'bridge':
        return run_bridge(ros_args)
    if opts.role == 'one_process':
        return run_one_process(ros_args, opts.reference_rate_hz)
    variants = [v for v in opts.variants.split(',') if v]
    figures = measure(variants, opts.seconds, opts.windows, opts.reference_rate_hz)
    print(table(figures, opts.seconds, opts.windows))
    print('\nCPU by thread [% of one core] (threads alive at both ends of a window; the rest of a '
          'process, threads that ended, is in the table only):')
    for v, f in figures['variants'].items():
        if f.get('windows'):
            ranked = sorted(f['threads_pct'].items(), key=lambda kv: -kv[1])
            print(f'- {v}: ' + ', '.join(f'{t} {c:.1f}' for t, c in ranked if c >= 0.1))
    if opts.json is not None:
        opts.json.write_text(json.dumps(figures, indent=2) + '\n', encoding='utf-8')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
