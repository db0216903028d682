"""
The fault campaign's chain: the whole ``sim-can`` chain with the interposer, spun and sampled.

A :class:`FaultChain` is the chain ``wheelchair-bringup sim-can`` builds (its
:func:`~wheelchair_control.nodes.bringup.resolve`, its ``sim-can`` back-end, its
:class:`~wheelchair_control.nodes.bringup.BagRecorder`), with two changes:

- the controller's inputs and output run through an **interposer** (the harness node
  ``fault_harness``, :mod:`wheelchair_control.faults.harness_node`): ``ground_truth ->
  faults/pose``, ``odom -> faults/odom``, ``reference -> faults/reference``,
  ``faults/accel_cmd -> accel_cmd``; it passes every message on unchanged until an injector
  tells it to drop, delay, corrupt, reorder, re-stamp or repeat them;
- the trajectory is a straight line started for each injection from where the chair stands
  (``~/reset`` then ``~/start`` of the trajectory publisher), at the speed the campaign drew,
  and the simulated chair runs without the paper's random motion bias (it moves a chair whose
  wheels turn at all, even at 1e-9 rad/s, by up to 0.1 m/s, so no standstill could be seen).

The executor spins in its own thread; a sampler thread reads the simulated chair's ground
truth (true velocity and pose of C), the bridge's run state, the simulated drives' CiA 402
states and the controller's mode at :data:`SAMPLE_RATE_HZ` into a
:class:`~wheelchair_control.core.fault_metrics.Trace`.  :class:`SampledChain` is what the
campaign (:mod:`wheelchair_control.faults.runner`) reads of a chain and asks of it, by
explicit requests only; the deployment's chain
(:class:`~wheelchair_control.faults.deployment.DeploymentChain`) is one too.
"""

from __future__ import annotations

import gc
import math
from pathlib import Path
import queue
import threading
import time
from typing import Any, Callable

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
import numpy as np
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.fault_metrics import Trace
from wheelchair_control.faults.harness_node import CONTROLLER_REMAPS, HarnessNode
from wheelchair_control.nodes import bringup as bu
from wheelchair_control.nodes.can_msgs_util import parameter_values
from wheelchair_control.nodes.common import freeze_heap, poll_until
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.trajectory_publisher import TrajectoryPublisher

#: Rate of the sampler thread [Hz].
SAMPLE_RATE_HZ = 200.0
#: Acceleration of the reference's ramp to the drawn speed [m/s^2].
RAMP_ACCEL_MPS2 = 1.5
#: Time to wait for the bridge and drives to be enabled after a request [s].
ENABLE_WAIT_S = 3.0
#: Time to wait for a standstill after the harness asked for a stop [s].
STOP_WAIT_S = 6.0
#: Service call timeout [s].
SERVICE_TIMEOUT_S = 5.0
#: Length of the line driven for one injection [s of travel at the drawn speed].
LINE_S = 60.0


class ChainError(RuntimeError):
    """The harness could not bring the chain into the state an injection needs."""


class SampledChain:
    """
    What the campaign reads of a chain and asks of it: its samples and its nodes' services.

    A subclass fills ``rows`` and ``states`` from a sampler thread (under ``_rows_lock``),
    keeps ``truth_arrivals``, and gives ``harness`` (a :class:`HarnessNode`: service clients
    and ``tracking_error``), ``chair`` (the :class:`~.sim_can.SimChair`), ``bridge_values``,
    ``controller`` and ``bridge`` (``None`` when gone).
    """

    rows: list[tuple[float, ...]]
    states: list[tuple[float, str, bool, str]]
    requests: list[tuple[float, str]]
    truth_arrivals: list[float]
    _rows_lock: threading.Lock
    harness: HarnessNode
    chair: Any
    bridge_values: dict[str, Any]
    controller: Any
    bridge: Any

    # -- reading -------------------------------------------------------------------------

    @property
    def track_m(self) -> float:
        """Return the chair's wheel separation [m]."""
        return float(self.bridge_values['geometry.wheel_separation'])

    def trace(self, t0_s: float = -math.inf) -> Trace:
        """Return the samples from ``t0_s`` on."""
        with self._rows_lock:
            rows = [r for r in self.rows if r[0] >= t0_s] if t0_s > -math.inf else list(
                self.rows)
        return Trace.from_rows(rows, self.track_m)

    def speed_now(self) -> float:
        """Return the latest sampled speed [m/s]."""
        with self._rows_lock:
            if not self.rows:
                return 0.0
            _, v, w, *_ = self.rows[-1]
        return abs(v) + abs(w) * 0.5 * self.track_m

    def velocity_now(self) -> tuple[float, float]:
        """Return the latest sampled (v [m/s], omega [rad/s]) of C, signed."""
        with self._rows_lock:
            if not self.rows:
                return 0.0, 0.0
            _, v, w, *_ = self.rows[-1]
        return float(v), float(w)

    def still_for(self, hold_s: float, threshold_mps: float = 0.01) -> bool:
        """Return True when the speed has stayed below ``threshold_mps`` for ``hold_s``."""
        now = time.monotonic()
        with self._rows_lock:
            recent = [r for r in self.rows[-int(SAMPLE_RATE_HZ * (hold_s + 0.5)):]
                      if r[0] >= now - hold_s]
        if len(recent) < max(2, int(hold_s * SAMPLE_RATE_HZ * 0.5)):
            return False
        half = 0.5 * self.track_m
        return all(abs(r[1]) + abs(r[2]) * half < threshold_mps for r in recent)

    def last_state(self) -> tuple[float, str, bool, str]:
        """Return the latest (t, bridge state, drives enabled, controller mode)."""
        with self._rows_lock:
            return self.states[-1] if self.states else (0.0, 'unknown', False, 'unknown')

    def truth_gap_s(self, t0_s: float, t1_s: float) -> float:
        """Return the longest gap between recorded ``ground_truth`` messages in a window [s]."""
        times = [t for t in list(self.truth_arrivals) if t0_s <= t <= t1_s]
        edges = [t0_s, *times, t1_s]
        return float(np.max(np.diff(edges))) if len(edges) > 1 else math.inf

    def chair_pose(self) -> tuple[float, float, float]:
        """Return the true C pose."""
        p, _ = self.chair.true_state()
        return float(p.x), float(p.y), float(p.theta)

    # -- requests ------------------------------------------------------------------------

    def call(self, name: str, request: Any, timeout_s: float = SERVICE_TIMEOUT_S) -> Any:
        """Call one of the harness's services and return the response (logged as a request)."""
        client = self.harness.clients_by_name[name]
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise ChainError(f'service of {name} not available')
        self.requests.append((time.monotonic(), name))
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise ChainError(f'{name}: no response within {timeout_s:g} s')
            time.sleep(0.002)
        return future.result()

    def trigger(self, name: str) -> Any:
        """Call a Trigger service."""
        return self.call(name, Trigger.Request())

    def enable_controller(self, flag: bool) -> Any:
        """Call the controller's ``~/enable``."""
        return self.call('controller_enable', SetBool.Request(data=flag))

    def lifecycle(self, transition: int) -> bool:
        """Ask the bridge for a lifecycle transition; return its success."""
        req = ChangeState.Request()
        req.transition.id = transition
        return bool(self.call('bridge_lifecycle', req, timeout_s=20.0).success)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float,
                   period_s: float = 0.01) -> bool:
        """Poll ``predicate`` until it holds or ``timeout_s`` passes."""
        return poll_until(predicate, timeout_s, period_s)

    def bridge_ready(self) -> bool:
        """Return True with the bridge enabled and both drives Operation Enabled."""
        _, state, drives_on, _ = self.last_state()
        return state == 'enabled' and drives_on

    def stop_chair(self) -> bool:
        """Bring a moving chair to rest by requests (controller disable, bridge halt)."""
        if self.still_for(0.2):
            return True
        if self.controller is not None:
            self.enable_controller(False)
        if self.wait_until(lambda: self.still_for(0.2), 2.0):
            return True
        if self.bridge is not None:
            self.trigger('bridge_halt')
        return self.wait_until(lambda: self.still_for(0.2), STOP_WAIT_S)

    def reconfigure_bridge(self) -> bool:
        """Deactivate, clean up, configure and activate the bridge (lifecycle requests)."""
        for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP,
                           Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            try:
                self.lifecycle(transition)
            except ChainError:
                return False
        return self.wait_until(self.bridge_ready, ENABLE_WAIT_S)

    def enable_bridge(self) -> bool:
        """Enable the bridge: ``~/recover`` in fault, else ``~/enable``; reconfigure if refused."""
        _, state, _, _ = self.last_state()
        if state in ('fault', 'recovering'):
            self.trigger('bridge_recover')
            if self.wait_until(self.bridge_ready, ENABLE_WAIT_S):
                return True
        self.trigger('bridge_enable')
        if self.wait_until(self.bridge_ready, ENABLE_WAIT_S):
            return True
        return self.reconfigure_bridge()

    def start_line(self, speed_mps: float) -> float:
        """Start a line at ``speed_mps`` from where the chair stands; return the ramp time [s]."""
        raise NotImplementedError

    def start_trajectory(self) -> None:
        """
        Start the trajectory set up, by explicit requests only.

        Trajectory ``~/reset``, bridge enable or recover (:meth:`enable_bridge`), controller
        ``~/enable``, trajectory ``~/start``.
        """
        self.trigger('trajectory_reset')
        if not self.enable_bridge():
            raise ChainError(f'the bridge did not enable: {self.last_state()}')
        self.enable_controller(True)
        self.trigger('trajectory_start')


class FaultChain(SampledChain):
    """
    The ``sim-can`` chain with the interposer, spun in a thread and sampled (module docstring).

    Parameters
    ----------
    bag_dir:
        Where to record the bag (must not exist); ``None``: no recording.
    context:
        rclpy context (initialised).

    """

    def __init__(self, bag_dir: Path | None, context: Context | None = None) -> None:
        self.context = context
        self.bringup = bu.resolve('sim-can', realtime=True)
        platform = self.bringup.params['sim_platform']
        platform['bias.kind'] = 'none'
        traj = self.bringup.params['trajectory_publisher']
        traj.update({'trajectory.type': 'line', 'trajectory.speed_mps': 0.5,
                     'trajectory.length_m': 30.0, 'trajectory.ramp_s': 0.5,
                     'wait_for_start': True})
        self.controller_values = self.bringup.params['controller']
        self._work: queue.SimpleQueue[tuple[Callable[[], Any], Any]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self.rows: list[tuple[float, ...]] = []
        self.states: list[tuple[float, str, bool, str]] = []
        self.requests: list[tuple[float, str]] = []
        self.truth_arrivals: list[float] = []
        self.topic_counts: dict[str, int] = {}
        self._rows_lock = threading.Lock()
        self.bag_dir = bag_dir
        self.writer = None
        if bag_dir is not None:
            from rosbags.rosbag2 import StoragePlugin, Writer
            self.writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
            self.writer.open()
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes: list[Node] = []
        try:
            self._build()
        except Exception:
            self._teardown_nodes()
            raise
        freeze_heap()  # the chain's heap too, not only the imports (nodes.common.freeze_heap)
        self._spin_thread = threading.Thread(target=self._spin, name='faults-spin', daemon=True)
        self._spin_thread.start()
        self._sample_thread = threading.Thread(target=self._sample, name='faults-sample',
                                               daemon=True)
        self._sample_thread.start()

    # -- construction --------------------------------------------------------------------

    def _build(self) -> None:
        self.recorder = bu.BagRecorder(
            self.writer, self._on_message,
            dict(bu.SIM_TOPICS, **{'/faults/pose': ('nav_msgs/msg/Odometry', False),
                                   '/faults/odom': ('nav_msgs/msg/Odometry', False),
                                   '/faults/reference': ('nav_msgs/msg/Odometry', False),
                                   '/faults/accel_cmd': ('geometry_msgs/msg/AccelStamped',
                                                         False)}),
            context=self.context)
        self._add(self.recorder)
        self.harness = HarnessNode(context=self.context)
        self._add(self.harness)
        backend = bu.BACKENDS['sim-can'](self.bringup, self.context)
        self.bridge, self.chair = backend[0], backend[1]
        for node in backend:
            self._add(node)
        self.bridge_values = parameter_values(self.bridge, CAN_BRIDGE)  # as in force
        self.trajectory = TrajectoryPublisher(
            context=self.context,
            parameter_overrides=self.bringup.parameters('trajectory_publisher'))
        self._add(self.trajectory)
        self.controller: Controller | None = None
        self.controller = self.new_controller(enabled=False)

    def new_controller(self, enabled: bool) -> Controller:
        """Build a controller on the interposer (``enabled`` as its parameter) and add it."""
        params = self.bringup.parameters('controller')
        params = [p for p in params if p.name != 'enabled'] + [Parameter('enabled', value=enabled)]
        node = Controller(context=self.context, parameter_overrides=params,
                          cli_args=CONTROLLER_REMAPS)
        self._add(node)
        return node

    def restart_controller(self) -> None:
        """Destroy the controller if any and start a new one, disabled (a supervisor)."""
        def restart() -> None:
            old, self.controller = self.controller, None
            if old is not None:
                self.remove_node(old)
            self.controller = self.new_controller(enabled=False)
        self.in_executor(restart)
        time.sleep(0.3)  # discovery of the new node's services

    def _add(self, node: Node) -> None:
        self.nodes.append(node)
        self.executor.add_node(node)

    def remove_node(self, node: Node) -> None:
        """Take a node off the executor and destroy it (call in the executor thread)."""
        self.executor.remove_node(node)
        if node in self.nodes:
            self.nodes.remove(node)
        node.destroy_node()

    def _on_message(self, topic: str, msg: Any) -> None:
        self.topic_counts[topic] = self.topic_counts.get(topic, 0) + 1
        if topic == '/ground_truth':
            self.truth_arrivals.append(time.monotonic())

    # -- threads -------------------------------------------------------------------------

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.01)
            except Exception as err:  # noqa: B902 - keep the chain alive, say so
                print(f'wheelchair-faults: executor: {type(err).__name__}: {err}')
            while True:
                try:
                    fn, box = self._work.get_nowait()
                except queue.Empty:
                    break
                try:
                    box['result'] = fn()
                except Exception as err:  # noqa: B902 - handed back to the caller
                    box['error'] = err
                box['done'].set()

    def in_executor(self, fn: Callable[[], Any], timeout_s: float = 30.0) -> Any:
        """Run ``fn`` in the executor's thread between two spins; return its result."""
        box: dict[str, Any] = {'done': threading.Event()}
        self._work.put((fn, box))
        if not box['done'].wait(timeout_s):
            raise ChainError('the executor thread did not run the work in time')
        if 'error' in box:
            raise box['error']
        return box.get('result')

    def _sample(self) -> None:
        period = 1.0 / SAMPLE_RATE_HZ
        chair = self.chair
        ids = list(chair.drives.drives)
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
            bridge = self.bridge
            bridge_state = bridge.run_state.value if bridge is not None else 'gone'
            drives_on = all(chair.drives.drives[i].state is State.OPERATION_ENABLED for i in ids)
            ctrl = self.controller
            mode = ctrl.loop.mode.value if ctrl is not None else 'gone'
            detected = (bridge_state != 'enabled' or not drives_on
                        or mode != Mode.TRACKING.value)
            err, err_t = self.harness.tracking_error
            if t - err_t > 0.3:
                err = math.nan
            with self._rows_lock:
                self.rows.append((t, v, w, pose.x, pose.y, 1.0 if detected else 0.0, err))
                self.states.append((t, bridge_state, drives_on, mode))

    def start_line(self, speed_mps: float) -> float:
        """
        Start a line at ``speed_mps`` from where the chair stands; return the ramp time [s].

        Bridge enable/recover, controller ``~/enable``, trajectory ``~/reset`` and ``~/start``.
        """
        ramp_s = speed_mps / RAMP_ACCEL_MPS2
        x, y, theta = self.chair_pose()
        params = [Parameter('trajectory.speed_mps', value=float(speed_mps)),
                  Parameter('trajectory.ramp_s', value=float(ramp_s)),
                  Parameter('trajectory.length_m', value=float(speed_mps * LINE_S)),
                  Parameter('trajectory.start_pose', value=[x, y, theta])]
        results = self.in_executor(lambda: self.trajectory.set_parameters(params))
        if not all(r.successful for r in results):
            raise ChainError(f'trajectory parameters refused: {[r.reason for r in results]}')
        self.start_trajectory()
        return ramp_s

    # -- end -----------------------------------------------------------------------------

    def _teardown_nodes(self) -> None:
        for node in list(self.nodes):
            try:
                self.executor.remove_node(node)
            except Exception:  # noqa: B902 - tearing down
                pass
            node.destroy_node()
        self.nodes = []

    def close(self) -> None:
        """Stop the threads, destroy the nodes (bridge first), close the bag."""
        try:
            self.in_executor(self._teardown_nodes, timeout_s=60.0)
        finally:
            self._stop.set()
            self._spin_thread.join(5.0)
            self._sample_thread.join(5.0)
            self.executor.shutdown()
            gc.unfreeze()
            if self.writer is not None:
                self.writer.close()
