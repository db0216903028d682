"""
The fault campaign on the deployment that ships (issue 16): the chair's nodes in processes.

``wheelchair-faults --deployment processes`` starts the chair's three nodes as
``chair.launch.py`` starts them, both ways: three processes (``single_process:=false``: the
``can_bridge``, ``controller`` and ``trajectory_publisher`` executables) or one
(``single_process:=true``: ``chair_stack``, its params file keyed by the nodes' fully qualified
names), each with its params from the chair's own files (``config/can_bridge.yaml``,
``config/controller_chair.yaml``, ``config/trajectory_publisher_chair.yaml``: command watchdog
0.25 s, heartbeats 0.3 s, RPDO deadline 100 ms, input timeout 0.5 s).  Only two things are
changed, as the launch file's arguments change them: the CAN interface (``can_interface:=remote``
and ``can_channel:=`` a python-can-remote bus server on 127.0.0.1) and the pose topic
(``pose_topic:=ground_truth``).  The fault classes that cut one node's output remap that one
topic of that node to a relay of the harness (``-r controller:accel_cmd:=faults/accel_cmd``), as
a ``remappings`` entry would.

The world runs in this (the harness's) process, at ``SCHED_FIFO`` when the process may (it
stands for hardware: drives, wheels and a localisation that do not starve with the chair's
computer): the bus server, the two simulated CiA 402 drives and the chair their wheels move
(:class:`~.sim_can.SimChair`, stamps on the computer's clock), a sampler of the true motion at
200 Hz, and the probe node (service clients, the relays, ``bridge_state`` and the controller's
mode from ``/diagnostics``).  The tracking error of a ride-through is the distance of the true C
to the latest ``reference`` carried forward to now (the controller publishes its own only every
``debug_topics_every`` steps).

Each injection is :func:`~.runner.inject_once` of the in-process campaign: explicit
requests only (bridge ``~/recover`` or ``~/enable``, controller ``~/enable``, trajectory
parameters over the ``set_parameters`` service, ``~/reset``, ``~/start``), a seeded speed and
instant at cruise, the fault, a watch for unrequested motion, the measurement; ``repair``
restarts a killed process as a supervisor (systemd ``Restart=``) would.
"""

from __future__ import annotations

from dataclasses import dataclass
import gc
import math
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import ListParameters, SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.fault_metrics import Expect, summarise_class
from wheelchair_control.core.geometry import c_from_g
from wheelchair_control.core.param_specs import CONTROLLER, SIM_PLATFORM, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node, write_params_file
from wheelchair_control.faults import catalogue
from wheelchair_control.faults.bus import LocalBusServer, normal_priority
from wheelchair_control.faults.chain import (ChainError, LINE_S, SAMPLE_RATE_HZ, SampledChain,
                                             SERVICE_TIMEOUT_S, STOP_WAIT_S)
from wheelchair_control.faults.filters import DropFor
from wheelchair_control.faults.harness_node import HarnessNode
from wheelchair_control.faults.injectors import cpu_starvation_injector, Injector
from wheelchair_control.faults.runner import (ClassRun, CRUISE_DELAY_S, fmt_s, inject_once,
                                              MIN_SPEED_MPS)
from wheelchair_control.nodes.common import freeze_heap, latched, poll_until, reliable
from wheelchair_control.nodes.sim_can import SimChair

#: The chair's params file of each node (``chair.launch.py``'s defaults).
CHAIR_FILES = {'can_bridge': 'can_bridge.yaml', 'controller': 'controller_chair.yaml',
               'trajectory_publisher': 'trajectory_publisher_chair.yaml'}
#: The simulated chair's params (geometry, localisation rate); its random bias is off.
PLATFORM_FILE = 'sim_platform_chair.yaml'
#: The module of each executable (``setup.py``'s console scripts).
MODULES = {'can_bridge': 'wheelchair_control.nodes.can_bridge',
           'controller': 'wheelchair_control.nodes.controller',
           'trajectory_publisher': 'wheelchair_control.nodes.trajectory_publisher',
           'chair_stack': 'wheelchair_control.nodes.chair_stack'}
#: The pose topic given to the controller (``pose_topic:=``): the simulated chair's truth.
POSE_TOPIC = 'ground_truth'
#: The two ways ``chair.launch.py`` starts the nodes: name -> ``single_process``.
WAYS = {'three_processes': False, 'one_process': True}
#: Time for the stack to start and enable the drives [s] (imports, DDS discovery, boot).
START_TIMEOUT_S = 30.0
#: Time for a restarted process to come up [s].
RESTART_TIMEOUT_S = 20.0
#: Age beyond which the reference is not carried forward for the tracking error [s].
REFERENCE_MAX_AGE_S = 0.5
#: How long a stopped process is held (SIGSTOP, then SIGCONT) [s] (issue 16).
HANG_S = (0.05, 2.0)
#: How long a node's output is lost [s].
OUTPUT_LOSS_S = (0.1, 2.0)
#: The trajectory's ramp as a share of the bridge's acceleration limit (the chair file's 0.8
#: m/s^2 is below the in-process campaign's ramp: the chair would lag it, then overshoot).
RAMP_SHARE = 0.5
#: How far the computer's clock steps [s].
CLOCK_STEP_S = 5.0
#: A longer wait of the simulated chair's physics thread is said in the injection's notes: the
#: rig itself stalled (the drives' frames and the wheels' motion wait with it), which hardware
#: drives do not [s].
HARNESS_STALL_S = 0.05


def chair_params(can_interface: str, can_channel: str) -> dict[str, dict[str, Any]]:
    """
    Return each node's parameters as ``chair.launch.py`` gives them, from the chair's files.

    The file's entries for the node (``/**`` first), the CAN overrides for the bridge
    (``can_interface``, ``can_channel``), ``use_sim_time`` false.
    """
    out = {}
    for node, name in CHAIR_FILES.items():
        values = params_for_node([config_dir() / name], node)
        if node == 'can_bridge':
            values.update({'can.interface': can_interface, 'can.channel': can_channel})
        out[node] = dict(values, use_sim_time=False)
    return out


def launch_commands(single_process: bool, params: dict[str, dict[str, Any]], work: Path,
                    remaps: dict[str, list[tuple[str, str]]] | None = None
                    ) -> dict[str, list[str]]:
    """
    Return the processes' command lines, as ``chair.launch.py`` builds them.

    ``remaps``: node name -> extra (from, to) remappings of that node only
    (``-r node:from:=to``); the controller's and the trajectory publisher's ``pose`` go to
    :data:`POSE_TOPIC`.
    """
    remaps = remaps or {}
    extra = [arg for node, pairs in remaps.items() for a, b in pairs
             for arg in ('-r', f'{node}:{a}:={b}')]
    if single_process:
        path = work / 'chair_stack.yaml'
        write_params_file(path, {f'/{node}': values for node, values in params.items()})
        return {'chair_stack': [sys.executable, '-m', MODULES['chair_stack'], '--ros-args',
                                '--params-file', str(path), '-r', f'pose:={POSE_TOPIC}',
                                *extra]}
    commands = {}
    for node, values in params.items():
        path = work / f'{node}.yaml'
        write_params_file(path, {node: values})
        cmd = [sys.executable, '-m', MODULES[node], '--ros-args', '--params-file', str(path)]
        if node in ('controller', 'trajectory_publisher'):
            cmd += ['-r', f'pose:={POSE_TOPIC}']
        commands[node] = cmd + extra
    return commands


class ProbeNode(HarnessNode):
    """The harness node of the deployment: clients, relays, the nodes' states, the reference."""

    def __init__(self, streams: dict[str, tuple[str, str, Any]], **kwargs: Any) -> None:
        super().__init__(streams=streams, controller_error=False, **kwargs)
        self.bridge_state = 'unknown'
        self.controller_mode = 'unknown'
        #: the bridge's SYNC-loop figures of its latest diagnostics (``sync_steps``, ...)
        self.bridge_sync: dict[str, str] = {}
        #: (arrival monotonic s, x, y, theta, v, omega) of the latest reference
        self.reference: tuple[float, ...] | None = None
        self.create_subscription(String, 'bridge_state', self._on_state, latched())
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 reliable(10))
        self.create_subscription(Odometry, 'reference', self._on_reference, reliable(10))
        self.clients_by_name['trajectory_parameters'] = self.create_client(
            SetParameters, 'trajectory_publisher/set_parameters')
        #: a harmless request each node answers once it serves
        self.list_clients = {node: self.create_client(ListParameters, f'{node}/list_parameters')
                             for node in ('can_bridge', 'controller', 'trajectory_publisher')}

    def _on_state(self, msg: String) -> None:
        self.bridge_state = msg.data

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith('controller:'):
                for kv in status.values:
                    if kv.key == 'mode':
                        self.controller_mode = kv.value
            elif status.name == 'can_bridge: bridge':
                sync = {kv.key: kv.value for kv in status.values if kv.key.startswith('sync_')}
                if sync:
                    self.bridge_sync = sync

    def _on_reference(self, msg: Odometry) -> None:
        from wheelchair_control.nodes.conversions import odometry_to_reference_args
        _, x, y, theta, v, omega = odometry_to_reference_args(msg)
        self.reference = (time.monotonic(), x, y, theta, v, omega)


def reference_error_m(reference: tuple[float, ...] | None, now_s: float, x_m: float,
                      y_m: float, a_m: float) -> float:
    """
    Return the distance of C at (x, y) to ``reference`` carried forward to ``now_s`` [m].

    ``reference`` is (arrival s, x, y, theta, v, omega) of a ``reference`` message: the pose of
    G (``a_m`` ahead of C), the twist at C; C is carried along its arc.
    """
    if reference is None or now_s - reference[0] > REFERENCE_MAX_AGE_S:
        return math.nan
    t0, x_g, y_g, theta, v, omega = reference
    x, y = c_from_g(x_g, y_g, theta, a_m)
    dt = now_s - t0
    if abs(omega) > 1e-6:
        x += v / omega * (math.sin(theta + omega * dt) - math.sin(theta))
        y -= v / omega * (math.cos(theta + omega * dt) - math.cos(theta))
    else:
        x += v * math.cos(theta) * dt
        y += v * math.sin(theta) * dt
    return math.hypot(x_m - x, y_m - y)


class DeploymentChain(SampledChain):
    """
    The deployed chair (module docstring) with the world and the probe in this process.

    Parameters
    ----------
    single_process:
        ``chair.launch.py``'s ``single_process``.
    log_dir:
        Where each process's output goes (``<name>.log``); ``None``: discarded.
    context:
        rclpy context (initialised) of the world and the probe.
    remaps:
        Node -> extra remappings of that node (the relays of the output-loss classes).
    overrides:
        Node -> parameters that replace the chair file's (none in the campaign).

    """

    def __init__(self, single_process: bool, log_dir: Path | None, context: Context,
                 remaps: dict[str, list[tuple[str, str]]] | None = None,
                 overrides: dict[str, dict[str, Any]] | None = None) -> None:
        self.single_process = single_process
        self.log_dir = log_dir
        self.rows, self.states, self.requests, self.truth_arrivals = [], [], [], []
        self._rows_lock = threading.Lock()
        self._stop = threading.Event()
        self.stopped: set[str] = set()  # processes held by SIGSTOP
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.bus = LocalBusServer()
        self._work = Path(tempfile.mkdtemp(prefix='wheelchair-deployment-'))
        self.params = chair_params('remote', self.bus.url)
        for node, values in (overrides or {}).items():
            self.params[node].update(values)
        self.bridge_values = CAN_BRIDGE.resolve(self.params['can_bridge'])
        self.controller_values = CONTROLLER.resolve(
            {k: v for k, v in self.params['controller'].items() if k != 'use_sim_time'})
        TRAJECTORY_PUBLISHER.resolve(
            {k: v for k, v in self.params['trajectory_publisher'].items()
             if k != 'use_sim_time'})
        platform = params_for_node([config_dir() / PLATFORM_FILE], SIM_PLATFORM.node_name)
        platform['bias.kind'] = 'none'
        relays = {f'{node}:{a}': (b, a, _TOPIC_TYPES[a])
                  for node, pairs in (remaps or {}).items() for a, b in pairs}
        self.commands = launch_commands(single_process, self.params, self._work, remaps)
        self.executor = SingleThreadedExecutor(context=context)
        self.chair = SimChair(SIM_PLATFORM.resolve(platform), self.bridge_values,
                              stamps_follow_clock=True, context=context)
        self.harness = ProbeNode(relays, context=context)
        for node in (self.chair, self.harness):
            self.executor.add_node(node)
        # the world's heap (canopen's drives, rclpy) out of the collector's walk, as the
        # stack's executables do: a full collection held the GIL for ~50 ms, and the drives'
        # frames and the chair's ground_truth waited with it (spurious stops in --availability)
        freeze_heap()
        self._threads = [threading.Thread(target=self._spin, name='deploy-spin', daemon=True),
                         threading.Thread(target=self._sample, name='deploy-sample',
                                          daemon=True)]
        for thread in self._threads:
            thread.start()
        try:
            # the bridge last (it enables the drives: its heartbeat must not be starved by the
            # others' start-up); a bridge that faulted meanwhile is recovered by request
            for name in sorted(self.commands, key=lambda n: n == 'can_bridge'):
                if not self.restart_process(name):
                    raise ChainError(f'{name} did not start in {RESTART_TIMEOUT_S:g} s')
            if not (self.wait_until(self.bridge_ready, START_TIMEOUT_S)
                    or self.enable_bridge()):
                raise ChainError(f'the stack did not enable the drives in '
                                 f'{START_TIMEOUT_S:g} s: {self.last_state()}')
        except BaseException:
            self.close()
            raise

    # -- processes -----------------------------------------------------------------------

    def process_of(self, node: str) -> str:
        """Return the process that runs ``node``."""
        return 'chair_stack' if self.single_process else node

    def alive(self, name: str) -> bool:
        """Return True when process ``name`` runs and is not held by SIGSTOP."""
        proc = self.procs.get(name)
        return proc is not None and proc.poll() is None and name not in self.stopped

    def start_process(self, name: str) -> None:
        """Start process ``name`` (its output appended to ``<log_dir>/<name>.log``)."""
        out: Any = subprocess.DEVNULL
        if self.log_dir is not None:
            out = open(self.log_dir / f'{name}.log', 'ab')
        try:
            self.procs[name] = subprocess.Popen(self.commands[name], stdout=out,
                                                stderr=subprocess.STDOUT,
                                                preexec_fn=normal_priority)
        finally:
            if self.log_dir is not None:
                out.close()

    def signal_process(self, name: str, sig: int) -> None:
        """Send ``sig`` to process ``name``; SIGKILL reaps it."""
        proc = self.procs[name]
        if proc.poll() is not None:
            return
        os.kill(proc.pid, sig)
        if sig == signal.SIGSTOP:
            self.stopped.add(name)
        elif sig == signal.SIGCONT:
            self.stopped.discard(name)
        elif sig == signal.SIGKILL:
            proc.wait()
            self.stopped.discard(name)

    def restart_process(self, name: str) -> bool:
        """Start a dead process again and wait until it serves (a supervisor's restart)."""
        if self.alive(name):
            return True
        self.start_process(name)
        nodes = list(CHAIR_FILES) if name == 'chair_stack' else [name]
        deadline = time.monotonic() + RESTART_TIMEOUT_S
        for node in nodes:  # answered by the new process (the dead one's may linger in DDS)
            if not poll_until(lambda n=node: self._answers(n, deadline), RESTART_TIMEOUT_S,
                              0.1):
                return False
        return True

    def _answers(self, node: str, deadline: float) -> bool:
        """Return True when ``node`` answers ``list_parameters`` within 1 s."""
        client = self.harness.list_clients[node]
        if not client.service_is_ready():
            return False
        future = client.call_async(ListParameters.Request())
        return poll_until(future.done, min(1.0, max(0.0, deadline - time.monotonic())), 0.01)

    # -- threads -------------------------------------------------------------------------

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.01)
            except Exception as err:  # noqa: B902 - keep the probe alive, say so
                print(f'wheelchair-faults: executor: {type(err).__name__}: {err}')

    def _sample(self) -> None:
        period = 1.0 / SAMPLE_RATE_HZ
        chair = self.chair
        ids = list(chair.drives.drives)
        a_m = float(self.controller_values['geometry.a_m'])
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()
            t = time.monotonic()
            pose, (v, w) = chair.true_state()
            state, mode = self.harness.bridge_state, self.harness.controller_mode
            drives_on = all(chair.drives.drives[i].state is State.OPERATION_ENABLED for i in ids)
            detected = state != 'enabled' or not drives_on or mode != 'tracking'
            err = reference_error_m(self.harness.reference, t, pose.x, pose.y, a_m)
            self.harness.tracking_error = (err, t)
            with self._rows_lock:
                self.rows.append((t, v, w, pose.x, pose.y, 1.0 if detected else 0.0, err))
                self.states.append((t, state, drives_on, mode))

    # -- requests ------------------------------------------------------------------------

    @property
    def controller(self) -> bool:  # type: ignore[override]
        """Return True when the controller's process runs (not held)."""
        return self.alive(self.process_of('controller'))

    @property
    def bridge(self) -> bool:  # type: ignore[override]
        """Return True when the bridge's process runs (not held)."""
        return self.alive(self.process_of('can_bridge'))

    def call(self, name: str, request: Any, timeout_s: float = SERVICE_TIMEOUT_S) -> Any:
        """Call a service (:meth:`SampledChain.call`) of a node whose process runs."""
        node = ('can_bridge' if name.startswith('bridge') else 'controller'
                if name.startswith('controller') else 'trajectory_publisher')
        if not self.alive(self.process_of(node)):
            raise ChainError(f'{name}: the {node} process is not running')
        return super().call(name, request, timeout_s)

    def stop_chair(self) -> bool:
        """Bring a moving chair to rest by requests (a node that is gone is skipped)."""
        try:
            return super().stop_chair()
        except ChainError:
            return self.wait_until(lambda: self.still_for(0.2), STOP_WAIT_S)

    def start_line(self, speed_mps: float) -> float:
        """
        Start a line at ``speed_mps`` from where the chair stands; return the ramp time [s].

        The trajectory's speed, ramp, length and start pose over its ``set_parameters``
        service (as ``ros2 param set``), then the requests of :class:`~.chain.FaultChain`.
        """
        ramp_s = speed_mps / (RAMP_SHARE * self.bridge_values['limits.linear.x.max_acceleration'])
        x, y, theta = self.chair_pose()
        self.set_trajectory([
            Parameter('trajectory.speed_mps', value=float(speed_mps)),
            Parameter('trajectory.ramp_s', value=float(ramp_s)),
            Parameter('trajectory.length_m', value=float(speed_mps * LINE_S)),
            Parameter('trajectory.start_pose', value=[x, y, theta])])
        self.start_trajectory()
        return ramp_s

    def set_trajectory(self, parameters: list[Parameter]) -> None:
        """Set the trajectory publisher's parameters over its ``set_parameters`` service."""
        request = SetParameters.Request()
        request.parameters = [p.to_parameter_msg() for p in parameters]
        results = self.call('trajectory_parameters', request).results
        if not all(r.successful for r in results):
            raise ChainError(f'trajectory parameters refused: {[r.reason for r in results]}')

    # -- end -----------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the stack (SIGINT: its controlled stop), the probe, the world, the bus."""
        for name in self.procs:
            if name in self.stopped:
                self.signal_process(name, signal.SIGCONT)
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self._stop.set()
        for thread in self._threads:
            thread.join(5.0)
        self.executor.shutdown()
        for node in (self.harness, self.chair):
            node.destroy_node()
        self.bus.close()
        gc.unfreeze()


#: Message type of each topic a relay may carry.
_TOPIC_TYPES = {'accel_cmd': AccelStamped, 'reference': Odometry, 'odom': Odometry}


# ------------------------------------------------------------------------------ injectors

class ProcessSignal(Injector):
    """SIGSTOP a node's process for ``hang_s`` then SIGCONT, or SIGKILL it (``hang_s`` None)."""

    def __init__(self, node: str, hang_s: float | None) -> None:
        self.node, self.hang_s = node, hang_s
        self._timer: threading.Timer | None = None

    def start(self, chain: Any) -> None:
        name = chain.process_of(self.node)
        if self.hang_s is None:
            chain.signal_process(name, signal.SIGKILL)
            return
        chain.signal_process(name, signal.SIGSTOP)
        self._timer = threading.Timer(self.hang_s, chain.signal_process,
                                      (name, signal.SIGCONT))
        self._timer.start()

    def stop(self, chain: Any) -> None:
        if self._timer is not None:
            self._timer.join()

    def repair(self, chain: Any) -> None:
        name = chain.process_of(self.node)
        if name in chain.stopped:
            chain.signal_process(name, signal.SIGCONT)
        if not chain.restart_process(name):
            raise ChainError(f'{name} did not come back after its restart')


class RelayLoss(Injector):
    """Every message on a node's relayed output topic lost for ``duration_s``."""

    def __init__(self, stream: str, duration_s: float) -> None:
        self.stream, self.duration_s = stream, duration_s

    def start(self, chain: Any) -> None:
        chain.harness.set_filter(self.stream, DropFor(self.duration_s))

    def stop(self, chain: Any) -> None:
        chain.harness.set_filter(self.stream, None)


class CanOutputLoss(Injector):
    """Every frame the drives receive (the bridge's CAN output) lost for ``duration_s``."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self._timer: threading.Timer | None = None

    def start(self, chain: Any) -> None:
        drives = chain.chair.drives
        drives.set_frame_loss(1.0, receive=True, transmit=False)
        self._timer = threading.Timer(self.duration_s, drives.set_frame_loss, (0.0,))
        self._timer.start()

    def stop(self, chain: Any) -> None:
        if self._timer is not None:
            self._timer.join()
        chain.chair.drives.set_frame_loss(0.0)


class FrameLoss(Injector):
    """A share of the frames of both directions lost at the drives."""

    def __init__(self, probability: float, seed: int) -> None:
        self.probability, self.seed = probability, seed

    def start(self, chain: Any) -> None:
        chain.chair.drives.set_frame_loss(self.probability, self.seed)

    def stop(self, chain: Any) -> None:
        chain.chair.drives.set_frame_loss(0.0)


class SystemClockStep(Injector):
    """
    The computer's clock (``CLOCK_REALTIME``) steps by ``offset_s``; set right again after.

    Every process of the stack reads it (ROS time, stamps, rcl timers); the monotonic clock
    does not step.  ``stop`` sets the clock to where it would be without the step.
    """

    def __init__(self, offset_s: float) -> None:
        self.offset_s = offset_s
        self._base: tuple[float, float] | None = None

    def start(self, chain: Any) -> None:
        self._base = (time.clock_gettime(time.CLOCK_REALTIME), time.monotonic())
        time.clock_settime(time.CLOCK_REALTIME, self._base[0] + self.offset_s)

    def stop(self, chain: Any) -> None:
        if self._base is not None:
            real, mono = self._base
            time.clock_settime(time.CLOCK_REALTIME, real + (time.monotonic() - mono))
            self._base = None


# ------------------------------------------------------------------------------ classes

@dataclass(frozen=True)
class DeploymentClass:
    """
    A fault class of the deployment: a :class:`~.catalogue.FaultClass` and what it needs.

    ``remaps``: node -> (topic, relay topic) of the node's output that runs through the
    harness for this class; ``ways``: the deployments it applies to.
    """

    fault: catalogue.FaultClass
    remaps: tuple[tuple[str, str, str], ...] = ()
    ways: tuple[str, ...] = tuple(WAYS)


def _uniform(bounds: tuple[float, float], seed: int) -> float:
    return random.Random(seed).uniform(*bounds)


def _classes() -> dict[str, DeploymentClass]:
    """Return the deployment's classes by name."""
    FC = catalogue.FaultClass
    out: list[DeploymentClass] = []
    victims = (('can_bridge', 'master_heartbeat'), ('controller', 'cmd'),
               ('trajectory_publisher', 'input'))
    for node, bound in victims:
        out.append(DeploymentClass(FC(
            f'{node}_sigstop', f'the {node} process stopped (SIGSTOP, every lock held) for a '
            f'random {HANG_S[0]:g}-{HANG_S[1]:g} s, then SIGCONT', Expect.EITHER, bound,
            lambda seed, n=node: ProcessSignal(n, _uniform(HANG_S, seed)),
            active_s=HANG_S[1]), ways=('three_processes',)))
        out.append(DeploymentClass(FC(
            f'{node}_sigkill', f'the {node} process killed (SIGKILL); a supervisor restarts '
            'it after the measurement', Expect.STOP, bound,
            lambda seed, n=node: ProcessSignal(n, None)), ways=('three_processes',)))
    out.append(DeploymentClass(FC(
        'chair_stack_sigstop', f'the chair_stack process stopped (SIGSTOP) for a random '
        f'{HANG_S[0]:g}-{HANG_S[1]:g} s, then SIGCONT', Expect.EITHER, 'master_heartbeat',
        lambda seed: ProcessSignal('can_bridge', _uniform(HANG_S, seed)), active_s=HANG_S[1]),
        ways=('one_process',)))
    out.append(DeploymentClass(FC(
        'chair_stack_sigkill', 'the chair_stack process killed (SIGKILL); restarted after',
        Expect.STOP, 'master_heartbeat', lambda seed: ProcessSignal('can_bridge', None)),
        ways=('one_process',)))
    for node, topic, bound in (('controller', 'accel_cmd', 'cmd'),
                               ('trajectory_publisher', 'reference', 'input'),
                               ('can_bridge', 'odom', 'input')):
        out.append(DeploymentClass(FC(
            f'{node}_{topic}_lost', f'every {topic} of the {node} lost for a random '
            f'{OUTPUT_LOSS_S[0]:g}-{OUTPUT_LOSS_S[1]:g} s', Expect.EITHER, bound,
            lambda seed, s=f'{node}:{topic}': RelayLoss(s, _uniform(OUTPUT_LOSS_S, seed)),
            active_s=OUTPUT_LOSS_S[1]), remaps=((node, topic, f'faults/{topic}'),)))
    out.append(DeploymentClass(FC(
        'can_bridge_can_output_lost', 'every frame of the bridge lost before the drives for a '
        f'random {OUTPUT_LOSS_S[0]:g}-{OUTPUT_LOSS_S[1]:g} s', Expect.EITHER,
        'master_heartbeat', lambda seed: CanOutputLoss(_uniform(OUTPUT_LOSS_S, seed)),
        active_s=OUTPUT_LOSS_S[1])))
    for name, offset, bound in (('clock_step_forward', CLOCK_STEP_S, 'input'),
                                ('clock_step_back', -CLOCK_STEP_S, 'cmd')):
        out.append(DeploymentClass(FC(
            name, f"the computer's clock (CLOCK_REALTIME) steps {abs(offset):g} s "
            f"{'forward' if offset > 0 else 'back'}", Expect.EITHER, bound,
            lambda seed, o=offset: SystemClockStep(o), active_s=1.5,
            release_after_watch=True)))
    out.append(DeploymentClass(FC(
        'cpu_starvation', 'a busy process per core at nice -10 for a random 1-3 s',
        Expect.EITHER, 'cmd', cpu_starvation_injector, active_s=3.0)))
    out.append(DeploymentClass(FC(
        'frame_loss_10pct', '10 % of the frames of both directions lost at the drives for '
        '1.5 s', Expect.EITHER, 'master_heartbeat', lambda seed: FrameLoss(0.10, seed),
        active_s=1.5)))
    for name in ('drive_heartbeat_lost', 'emcy', 'drive_fault', 'drive_leaves_op_enabled',
                 'drive_reboot', 'joystick_takeover'):
        out.append(DeploymentClass(catalogue.CLASSES[name]))
    return {c.fault.name: c for c in out}


CLASSES = _classes()


def class_names(way: str) -> list[str]:
    """Return the names of the classes of deployment ``way``."""
    return [name for name, c in CLASSES.items() if way in c.ways]


def run_deployment_class(cls: DeploymentClass, way: str, injections: int, seed: int,
                         out_dir: Path | None, context: Context,
                         log: Callable[[str], None] = print) -> ClassRun:
    """Start the deployment ``way`` and inject ``cls`` ``injections`` times."""
    start_wall = time.monotonic()
    rng = random.Random(f'{seed}:{way}:{cls.fault.name}')
    log_dir = None
    if out_dir is not None:
        log_dir = out_dir / f'{way}_{cls.fault.name}'
        log_dir.mkdir(parents=True, exist_ok=True)
    remaps: dict[str, list[tuple[str, str]]] = {}
    for node, topic, relay in cls.remaps:
        remaps.setdefault(node, []).append((topic, relay))
    chain = DeploymentChain(WAYS[way], log_dir, context, remaps)
    results = []
    windows = []
    try:
        bound = catalogue.stop_bound(cls.fault, chain.controller_values, chain.bridge_values)
        v_max = catalogue.max_speed_mps(chain.controller_values, chain.bridge_values)
        for i in range(injections):
            v = rng.uniform(MIN_SPEED_MPS, v_max)
            delay = rng.uniform(*CRUISE_DELAY_S)
            chain.chair.reset_physics_gap()
            r, _ = inject_once(chain, cls.fault, i, v, delay, rng.randrange(1 << 30),
                               bound)
            gap_s = chain.chair.physics_gap_max_s
            if gap_s > HARNESS_STALL_S:
                # said, not judged: the stop is measured as it happened
                r.notes.insert(0, f'the simulated drives stalled {gap_s * 1000:.0f} ms (the rig)')
            r.notes.append('no bag: the stack runs in its own processes')
            results.append(r)
            w = chain.trace(r.t_inject_s - 1.0).window(r.t_inject_s - 1.0, r.t_inject_s + 4.0)
            windows.append((w.t_s - r.t_inject_s, w.speed))
            log(f'  {way} {cls.fault.name} #{i}: v {r.v_inject_mps:.2f} m/s, detect '
                f'{fmt_s(r.detection_s)}, still {fmt_s(r.time_to_standstill_s)}, '
                f'{r.distance_m:.3f} m (d_max {r.d_max_m:.3f}), peak {r.peak_speed_mps:.2f}, '
                f'{"PASS" if r.passed else "FAIL"}'
                f'{": " + "; ".join(r.notes[:-1]) if r.notes[:-1] else ""}')
    finally:
        chain.close()
    summary = summarise_class(results, bound, cls.fault.expect, cls.fault.tracking_bound_m)
    summary['description'] = cls.fault.description
    summary['bags_intact'] = None
    summary['deployment'] = way
    return ClassRun(f'{way}/{cls.fault.name}', summary, results, windows,
                    time.monotonic() - start_wall)
