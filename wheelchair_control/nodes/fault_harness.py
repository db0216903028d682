"""
The fault campaign's harness: the whole ``sim-can`` chain, fault injectors, one run per class.

A :class:`FaultChain` is the chain ``wheelchair-bringup sim-can`` builds (its
:func:`~wheelchair_control.nodes.bringup.resolve`, its ``sim-can`` back-end, its
:class:`~wheelchair_control.nodes.bringup.BagRecorder`), with two changes:

- the controller's inputs and output run through an **interposer** (the harness node
  ``fault_harness``): ``ground_truth -> faults/pose``, ``odom -> faults/odom``,
  ``reference -> faults/reference``, ``faults/accel_cmd -> accel_cmd``; it passes every
  message on unchanged until an injector tells it to drop, delay, corrupt, reorder, re-stamp
  or repeat them;
- the trajectory is a straight line started for each injection from where the chair stands
  (``~/reset`` then ``~/start`` of the trajectory publisher), at the speed the campaign drew,
  and the simulated chair runs without the paper's random motion bias (it moves a chair whose
  wheels turn at all, even at 1e-9 rad/s, by up to 0.1 m/s, so no standstill could be seen).

The executor spins in its own thread; a sampler thread reads the simulated chair's ground
truth (true velocity and pose of C), the bridge's run state, the simulated drives' CiA 402
states and the controller's mode at :data:`SAMPLE_RATE_HZ` into a
:class:`~wheelchair_control.core.fault_metrics.Trace`.  The main thread runs the campaign:
for each injection it prepares the chain by explicit requests only (bridge ``~/recover`` when
in fault, else ``~/enable``; a lifecycle reconfigure when recovery is refused; controller
``~/enable``; trajectory ``~/start``), waits for a seeded random instant at cruise speed,
injects, observes until a standstill (or the class's deadline), releases the fault, watches
for :data:`RESUME_WATCH_S` that nothing moves without a request, then measures
(:func:`~wheelchair_control.core.fault_metrics.measure_injection`).

An injector is a small class with ``start(chain)``, ``stop(chain)`` and ``repair(chain)``
(what a supervisor would do after the measurement: restart a dead thread or a crashed node).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import gc
import math
import os
from pathlib import Path
import queue
import random
import shutil
import subprocess
import sys
import threading
import time
from typing import Any, Callable

import can
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy
from std_srvs.srv import SetBool, Trigger

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.sim_drive import DisableKind, FaultKind, SimDriveParams
from wheelchair_control.core.control_loop import BRAKING_TIME_CONSTANT_PERIODS, Mode
from wheelchair_control.core.fault_metrics import (Expect, InjectionResult, measure_injection,
                                                   StopBound, summarise_class, Trace)
from wheelchair_control.nodes import bringup as bu
from wheelchair_control.nodes.can_msgs_util import parameter_values
from wheelchair_control.nodes.common import freeze_heap, poll_until, reliable
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.fault_bus import normal_priority
from wheelchair_control.nodes.trajectory_publisher import TrajectoryPublisher
from wheelchair_control.offline.fault_report import check_bag

#: Rate of the sampler thread [Hz].
SAMPLE_RATE_HZ = 200.0
#: After a standstill, how long the harness watches for motion before its next request [s].
RESUME_WATCH_S = 1.2
#: Lowest speed drawn for an injection [m/s].
MIN_SPEED_MPS = 0.2
#: Acceleration of the reference's ramp to the drawn speed [m/s^2].
RAMP_ACCEL_MPS2 = 1.5
#: Random time at cruise speed before the injection [s] (uniform in this range).
CRUISE_DELAY_S = (0.1, 0.6)
#: The chair is at cruise when its speed is this close to the drawn speed [m/s] ...
CRUISE_TOLERANCE_MPS = 0.03
#: ... with a tracking error (of G to its reference) under this [m] ...
CRUISE_ERROR_M = 0.05
#: ... which it must reach within this time after the ramp [s].
CRUISE_WAIT_S = 4.0
#: Longest observation after the detection bound of the class [s].
OBSERVE_EXTRA_S = 2.5
#: Time to wait for the bridge and drives to be enabled after a request [s].
ENABLE_WAIT_S = 3.0
#: Time to wait for a standstill after the harness asked for a stop [s].
STOP_WAIT_S = 6.0
#: Service call timeout [s].
SERVICE_TIMEOUT_S = 5.0
#: Length of the line driven for one injection [s of travel at the drawn speed].
LINE_S = 60.0
#: Longest gap between two ``ground_truth`` messages in an intact recording of a window [s].
MAX_TRUTH_GAP_S = 0.5


# ------------------------------------------------------------------------------ interposer

class Filter:
    """Pass-through: what an injector's filter replaces.  ``due`` releases held messages."""

    def process(self, msg: Any, now_s: float) -> list[Any]:
        """Return the messages to publish now for ``msg``."""
        return [msg]

    def due(self, now_s: float) -> list[Any]:
        """Return held messages whose time has come."""
        return []

    def flush(self) -> list[Any]:
        """Return every held message (the fault ends)."""
        return []


class Drop(Filter):
    """Lose every message."""

    def process(self, msg: Any, now_s: float) -> list[Any]:
        return []


class Delay(Filter):
    """Deliver every message ``delay_s`` late (stamps unchanged)."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self.held: deque[tuple[float, Any]] = deque()

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.held.append((now_s + self.delay_s, msg))
        return self.due(now_s)

    def due(self, now_s: float) -> list[Any]:
        out = []
        while self.held and self.held[0][0] <= now_s:
            out.append(self.held.popleft()[1])
        return out

    def flush(self) -> list[Any]:
        out = [m for _, m in self.held]
        self.held.clear()
        return out


class Hold(Filter):
    """Hold every message; deliver them all at once when the fault ends (a late backlog)."""

    def __init__(self) -> None:
        self.held: list[Any] = []

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.held.append(msg)
        return []

    def flush(self) -> list[Any]:
        out, self.held = self.held, []
        return out


class Corrupt(Filter):
    """Set a field of every message to ``value`` (NaN, inf)."""

    def __init__(self, setter: Callable[[Any, float], None], value: float) -> None:
        self.setter, self.value = setter, value

    def process(self, msg: Any, now_s: float) -> list[Any]:
        self.setter(msg, self.value)
        return [msg]


class Swap(Filter):
    """Deliver the messages in pairs, the later one first (out of order)."""

    def __init__(self) -> None:
        self.held: Any = None

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.held is None:
            self.held = msg
            return []
        first, self.held = self.held, None
        return [msg, first]

    def flush(self) -> list[Any]:
        out = [] if self.held is None else [self.held]
        self.held = None
        return out


class FutureStamp(Filter):
    """Stamp the next ``count`` messages ``offset_s`` in the future, then pass."""

    def __init__(self, offset_s: float, count: int = 1) -> None:
        self.offset_ns, self.count = int(offset_s * 1e9), count

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.count > 0:
            self.count -= 1
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + self.offset_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return [msg]


class Restamp(FutureStamp):
    """Add ``offset_s`` to the stamp of every message (a clock stepped under its source)."""

    def __init__(self, offset_s: float) -> None:
        super().__init__(offset_s, count=1 << 62)


class DropFor(Filter):
    """Lose every message for ``duration_s`` from the first one, then pass (a gap, then back)."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self.since_s: float | None = None

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if self.since_s is None:
            self.since_s = now_s
        return [msg] if now_s - self.since_s >= self.duration_s else []


class Shift(Filter):
    """Move every pose by ``dx_m``, ``dy_m`` (a localisation jump; stamps unchanged)."""

    def __init__(self, dx_m: float, dy_m: float) -> None:
        self.dx_m, self.dy_m = dx_m, dy_m

    def process(self, msg: Any, now_s: float) -> list[Any]:
        msg.pose.pose.position.x += self.dx_m
        msg.pose.pose.position.y += self.dy_m
        return [msg]


class CorruptOnce(Corrupt):
    """Set a field of the first message to ``value`` (one glitch), then pass."""

    def __init__(self, setter: Callable[[Any, float], None], value: float) -> None:
        super().__init__(setter, value)
        self.done = False

    def process(self, msg: Any, now_s: float) -> list[Any]:
        if not self.done:
            self.done = True
            self.setter(msg, self.value)
        return [msg]


class Repeat(Filter):
    """Deliver every message ``times`` times (a command storm)."""

    def __init__(self, times: int) -> None:
        self.times = times

    def process(self, msg: Any, now_s: float) -> list[Any]:
        return [msg] * self.times


def set_pose_x(msg: Odometry, value: float) -> None:
    """Corrupt the position of a pose."""
    msg.pose.pose.position.x = value


def set_twist_v(msg: Odometry, value: float) -> None:
    """Corrupt the velocity of an odometry."""
    msg.twist.twist.linear.x = value


#: Interposed streams: name -> (source topic, topic the controller reads/writes, type).
STREAMS = {'pose': ('ground_truth', 'faults/pose', Odometry),
           'odom': ('odom', 'faults/odom', Odometry),
           'reference': ('reference', 'faults/reference', Odometry),
           'accel_cmd': ('faults/accel_cmd', 'accel_cmd', AccelStamped)}
#: The controller's remaps onto the interposer.
CONTROLLER_REMAPS = ['--ros-args', '-r', 'pose:=faults/pose', '-r', 'odom:=faults/odom',
                     '-r', 'reference:=faults/reference', '-r', 'accel_cmd:=faults/accel_cmd']


class HarnessNode(Node):
    """
    The interposer, the tracking-error probe and the service clients of the harness.

    ``streams`` (default :data:`STREAMS`): name -> (source topic, target topic, type) of each
    stream passed on through a :class:`Filter`; ``controller_error``: take ``tracking_error``
    from the controller's ``~/tracking_error`` (else its owner sets it).
    """

    def __init__(self, streams: dict[str, tuple[str, str, Any]] | None = None,
                 controller_error: bool = True, **kwargs: Any) -> None:
        super().__init__('fault_harness', **kwargs)
        streams = STREAMS if streams is None else streams
        self.filters: dict[str, Filter] = {name: Filter() for name in streams}
        self._pubs: dict[str, Any] = {}
        for name, (source, target, kind) in streams.items():
            self._pubs[name] = self.create_publisher(kind, target, reliable(50))
            self.create_subscription(kind, source, self._receiver(name), reliable(50))
        self.tracking_error: tuple[float, float] = (math.nan, 0.0)  # (m, monotonic s)
        if controller_error:  # else the owner measures it
            self.create_subscription(Vector3Stamped, 'controller/tracking_error',
                                     self._on_tracking_error, reliable(10))
        self.create_timer(0.005, self._release_due)
        self.joy_pub = self.create_publisher(Joy, 'joy', reliable(10))
        self.clients_by_name = {
            'bridge_enable': self.create_client(Trigger, 'can_bridge/enable'),
            'bridge_recover': self.create_client(Trigger, 'can_bridge/recover'),
            'bridge_halt': self.create_client(Trigger, 'can_bridge/halt'),
            'bridge_lifecycle': self.create_client(ChangeState, 'can_bridge/change_state'),
            'controller_enable': self.create_client(SetBool, 'controller/enable'),
            'trajectory_reset': self.create_client(Trigger, 'trajectory_publisher/reset'),
            'trajectory_start': self.create_client(Trigger, 'trajectory_publisher/start'),
        }

    def _receiver(self, name: str) -> Callable[[Any], None]:
        def receive(msg: Any) -> None:
            for out in self.filters[name].process(msg, time.monotonic()):
                self._pubs[name].publish(out)
        return receive

    def _release_due(self) -> None:
        now = time.monotonic()
        for name, filt in self.filters.items():
            for out in filt.due(now):
                self._pubs[name].publish(out)

    def set_filter(self, name: str, filt: Filter | None) -> None:
        """Replace a stream's filter (``None``: pass-through); flush what the old one held."""
        old = self.filters[name]
        self.filters[name] = filt or Filter()
        for out in old.flush():
            self._pubs[name].publish(out)

    def _on_tracking_error(self, msg: Vector3Stamped) -> None:
        self.tracking_error = (math.hypot(msg.vector.x, msg.vector.y), time.monotonic())


# ------------------------------------------------------------------------------ the chain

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


# ------------------------------------------------------------------------------ injectors

class Injector:
    """A fault: ``start`` injects it, ``stop`` ends it, ``repair`` restores the chain after."""

    def start(self, chain: FaultChain) -> None:
        """Inject the fault."""

    def stop(self, chain: FaultChain) -> None:
        """End the fault."""

    def repair(self, chain: FaultChain) -> None:
        """Do what a supervisor does after the fault (restart a thread, a node)."""


class StreamFault(Injector):
    """An input fault at the interposer: ``make()`` is the filter of ``stream``."""

    def __init__(self, stream: str, make: Callable[[], Filter],
                 restart_controller: bool = False) -> None:
        self.stream, self.make = stream, make
        self.restart_controller = restart_controller

    def start(self, chain: FaultChain) -> None:
        filt = self.make()
        chain.in_executor(lambda: chain.harness.set_filter(self.stream, filt))

    def stop(self, chain: FaultChain) -> None:
        chain.in_executor(lambda: chain.harness.set_filter(self.stream, None))

    def repair(self, chain: FaultChain) -> None:
        if self.restart_controller:
            chain.restart_controller()


class Together(Injector):
    """Several injectors as one fault: started in order, stopped and repaired in reverse."""

    def __init__(self, *parts: Injector) -> None:
        self.parts = parts

    def start(self, chain: FaultChain) -> None:
        for part in self.parts:
            part.start(chain)

    def stop(self, chain: FaultChain) -> None:
        for part in reversed(self.parts):
            part.stop(chain)

    def repair(self, chain: FaultChain) -> None:
        for part in reversed(self.parts):
            part.repair(chain)


class CpuStarvation(Injector):
    """
    A competing load on every core at a higher priority (nice -10) for ``duration_s``.

    One busy process per core (issue 16's CPU starvation: a chair's computer also runs
    localisation and a planner); the chain's nodes keep their normal priority.
    """

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self._procs: list[subprocess.Popen[bytes]] = []

    def start(self, chain: FaultChain) -> None:
        code = ('import os, time; os.nice(-10); end = time.monotonic() + %r\n'
                'while time.monotonic() < end: pass') % self.duration_s
        self._procs = [subprocess.Popen([sys.executable, '-c', code], preexec_fn=normal_priority)
                       for _ in range(os.cpu_count() or 1)]

    def stop(self, chain: FaultChain) -> None:
        for proc in self._procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=5.0)
        self._procs = []


def cpu_starvation_injector(seed: int) -> Injector:
    """Busy processes at nice -10 on every core for a seeded 1-3 s."""
    return CpuStarvation(random.Random(seed).uniform(1.0, 3.0))


def _command_gap(seed: int) -> Injector:
    """accel_cmd lost for a seeded 0.2-1.0 s, then back (a controller that hangs a moment)."""
    gap_s = random.Random(seed).uniform(0.2, 1.0)
    return StreamFault('accel_cmd', lambda: DropFor(gap_s))


def _pose_jump(seed: int) -> Injector:
    """Shift the pose 2 m ahead, 2 m behind or 5 m sideways (seeded) for the fault."""
    dx, dy = random.Random(seed).choice(((2.0, 0.0), (-2.0, 0.0), (0.0, 5.0)))
    return StreamFault('pose', lambda: Shift(dx, dy))


def _odom_glitch_then_pose_lost(seed: int) -> Injector:
    """One odometry sample of 1.5, 3 or 9 m/s (seeded), then every pose lost (a stop)."""
    v = random.Random(seed).choice((1.5, 3.0, 9.0))
    return Together(StreamFault('odom', lambda: CorruptOnce(set_twist_v, v)),
                    StreamFault('pose', Drop))


class ControllerCrash(Injector):
    """The controller node dies (destroyed); a supervisor restarts it disabled afterwards."""

    def start(self, chain: FaultChain) -> None:
        ctrl = chain.controller

        def crash() -> None:
            chain.controller = None
            if ctrl is not None:
                chain.remove_node(ctrl)
        chain.in_executor(crash)

    def repair(self, chain: FaultChain) -> None:
        chain.restart_controller()


class ControllerHang(Injector):
    """
    The controller stops producing anything (its outputs are swallowed while hung).

    A real blocking call would stop every node of this one-process chain (one executor); from
    outside, a hung controller is a controller that publishes nothing.
    """

    def start(self, chain: FaultChain) -> None:
        ctrl = chain.controller
        assert ctrl is not None
        ctrl.outputs_muted = True  # the node's public seam

    def stop(self, chain: FaultChain) -> None:
        ctrl = chain.controller
        if ctrl is not None:
            ctrl.outputs_muted = False


class SyncThreadDeath(BaseException):
    """
    Raised inside the bridge's SYNC step to end its thread.

    Not an ``Exception``: no guard catches it, as a thread killed by the interpreter or a
    native crash.
    """


class SyncLoopFault(Injector):
    """
    The bridge's SYNC loop hangs (``hang``) or its thread dies (``die``).

    ``hang``: the SYNC thread blocks in its period wait (as in a stuck system call), outside
    the bridge's lock.  (A deadlock with the lock held would also freeze this one-process
    chain's shared executor, and with it the simulated world; on the chair the bridge is a
    process of its own.)  ``die``: the core's step raises :class:`SyncThreadDeath`, which no
    guard catches, and the thread ends.  Either way the bridge heartbeat and the RPDOs stop;
    the drives must stop by themselves.
    """

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self._release = threading.Event()

    def start(self, chain: FaultChain) -> None:
        release = self._release
        release.clear()
        if self.mode == 'die':
            def broken_step(now_s: float, now_mono_s: float) -> None:
                raise SyncThreadDeath('injected: the SYNC thread dies')
            chain.bridge.core.step = broken_step
            return
        sync = chain.bridge.sync_thread
        assert sync is not None
        _, stop = sync
        real_wait = type(stop).wait.__get__(stop)

        def stuck_wait(timeout: float | None = None) -> bool:
            while not release.is_set() and not real_wait(0.05):
                pass
            return real_wait(timeout)

        stop.wait = stuck_wait  # type: ignore[method-assign]

    def stop(self, chain: FaultChain) -> None:
        if self.mode == 'hang':
            self._release_loop(chain)

    def _release_loop(self, chain: FaultChain) -> None:
        core = chain.bridge.core
        if core is not None and 'step' in vars(core):
            del core.step
        thread_stop = (chain.bridge.sync_thread or (None, None))[1]
        if thread_stop is not None and 'wait' in vars(thread_stop):
            del thread_stop.wait
        self._release.set()

    def repair(self, chain: FaultChain) -> None:
        bridge = chain.bridge
        self._release_loop(chain)
        if self.mode == 'die':
            # a supervisor restarting the dead thread (as a process restart would)
            bridge.restart_sync_loop()


class ClockStep(Injector):
    """
    The computer's clock steps by ``offset_s`` (an NTP/chrony step), through an injectable clock.

    The offset is added where the bridge, the controller and the trajectory publisher read
    their node clock (their public ``clock_offset_s``; the monotonic clock never steps),
    and the interposer adds it to the stamps of the pose (the localisation runs on the same
    computer; the bridge stamps the odometry with its own patched clock), so every node sees
    one stepped clock.  The rclpy timers keep their period (a
    steady timer).  It is undone (stepped back) after the measurement.
    """

    def __init__(self, offset_s: float) -> None:
        self.offset_s = offset_s
        self._stepped: list[Any] = []

    def start(self, chain: FaultChain) -> None:
        offset_s = self.offset_s
        self._stepped = [chain.bridge, chain.controller, chain.trajectory]
        for node in self._stepped:
            node.clock_offset_s = offset_s  # the nodes' public seam
        # the localisation is stamped by the same computer (the bridge stamps the odometry
        # with its own, stepped, clock)
        chain.in_executor(lambda: chain.harness.set_filter('pose', Restamp(offset_s)))

    def stop(self, chain: FaultChain) -> None:
        for node in self._stepped:
            node.clock_offset_s = 0.0
        self._stepped = []
        chain.in_executor(lambda: chain.harness.set_filter('pose', None))

    def repair(self, chain: FaultChain) -> None:
        chain.restart_controller()  # its last stamps are from the other side of the step


def _left_drive(chain: FaultChain) -> Any:
    return chain.chair.drives.drives[chain.bridge_values['drives.left.node_id']]


class DriveHeartbeatLost(Injector):
    """One drive stops producing its heartbeat (it keeps driving)."""

    def start(self, chain: FaultChain) -> None:
        _left_drive(chain).node.nmt.stop_heartbeat()

    def stop(self, chain: FaultChain) -> None:
        _left_drive(chain).node.nmt.start_heartbeat(
            int(chain.bridge_values['drives.heartbeat_period_ms']))


class Emcy(Injector):
    """One drive sends an EMCY (DC link over-voltage) and carries on; EMCY reset at the end."""

    def start(self, chain: FaultChain) -> None:
        _left_drive(chain).send_emcy(0x3210, 0x05)

    def stop(self, chain: FaultChain) -> None:
        _left_drive(chain).node.emcy.reset()


class DriveFault(Injector):
    """One drive trips an over-current fault (Fault Reaction Active, EMCY, Fault)."""

    def start(self, chain: FaultChain) -> None:
        _left_drive(chain).inject_fault(FaultKind.OVER_CURRENT)


class DriveDisable(Injector):
    """One drive leaves Operation Enabled without a fault (its STO / quick-stop input)."""

    def start(self, chain: FaultChain) -> None:
        _left_drive(chain).inject_disable(DisableKind.STO)

    def stop(self, chain: FaultChain) -> None:
        _left_drive(chain).release_disable()


class DriveReboot(Injector):
    """One drive reboots (power dip): NMT reset of itself, boot-up frame, pre-operational."""

    def start(self, chain: FaultChain) -> None:
        _left_drive(chain).reboot()


class BusWrap(Injector):
    """
    Wrap ``send`` of the bridge's bus (and optionally of the drives' bus).

    ``loss``: drop each frame with this probability (seeded); ``fail``: every send raises
    ``CanOperationError``; ``bus_off``: a bus-off error frame reaches the bridge and its sends
    fail, as a CAN controller that went off the bus.
    """

    def __init__(self, loss: float = 0.0, fail: bool = False, bus_off: bool = False,
                 drives_too: bool = False, seed: int = 0) -> None:
        self.loss, self.fail, self.bus_off, self.drives_too = loss, fail, bus_off, drives_too
        self.rng = random.Random(seed)
        self._wrapped: list[Any] = []

    def _buses(self, chain: FaultChain) -> list[Any]:
        buses = [chain.bridge.master.bus]
        if self.drives_too:
            buses.append(chain.chair.drives.network.bus)
        return buses

    def start(self, chain: FaultChain) -> None:
        if self.bus_off:
            foreign = can.Bus(interface='virtual', channel=chain.bridge_values['can.channel'],
                              receive_own_messages=False)
            foreign.send(can.Message(arbitration_id=0x040, is_error_frame=True,
                                     is_extended_id=False, data=bytes(8)))
            foreign.shutdown()
        for bus in self._buses(chain):
            real = bus.send

            def send(msg: Any, timeout: float | None = None, _real: Any = real) -> None:
                if self.fail or self.bus_off:
                    raise can.CanOperationError('injected: send failed')
                if self.loss and self.rng.random() < self.loss:
                    return
                _real(msg, timeout)
            bus.send = send
            self._wrapped.append(bus)

    def stop(self, chain: FaultChain) -> None:
        for bus in self._wrapped:
            if 'send' in vars(bus):
                del bus.send
        self._wrapped = []


class Flood(Injector):
    """A foreign node floods the bus with high-priority frames (``rate_hz`` frames/s)."""

    def __init__(self, rate_hz: float = 3000.0) -> None:
        self.rate_hz = rate_hz
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, chain: FaultChain) -> None:
        self._stop.clear()
        bus = can.Bus(interface='virtual', channel=chain.bridge_values['can.channel'],
                      receive_own_messages=False)

        def run() -> None:
            msg = can.Message(arbitration_id=0x001, data=bytes(8), is_extended_id=False)
            burst = max(1, int(self.rate_hz / 100.0))
            try:
                while not self._stop.wait(0.01):
                    for _ in range(burst):
                        bus.send(msg)
            finally:
                bus.shutdown()
        self._thread = threading.Thread(target=run, name='faults-flood', daemon=True)
        self._thread.start()

    def stop(self, chain: FaultChain) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


class JoystickTakeover(Injector):
    """
    The occupant takes over mid-trajectory: pulls the joystick back until the chair stops.

    A thread publishes ``sensor_msgs/Joy`` at :data:`JOY_RATE_HZ` (as joy_node's autorepeat
    does): the forward axis pulled back to ``pull`` (beyond the deadband: a deflection) while
    the chair moves forward faster than :data:`JOY_RELEASE_MPS`, then neutral (released: the
    occupant lets go once the chair stands or starts to back up).  The bridge must switch to
    ``manual`` at once (the controller idles), brake the chair through its limiter towards the
    joystick's reverse command, hold it at rest once released, and give nothing back to
    autonomy without an ``~/enable``.  ``stop`` ends the messages (a silent joystick is no input).
    """

    def __init__(self, pull: float = -0.5) -> None:
        self.pull = pull
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, chain: FaultChain) -> None:
        self._stop.clear()
        harness = chain.harness
        axes = chain.bridge_values['joystick.axis_linear'], chain.bridge_values[
            'joystick.axis_angular']

        def run() -> None:
            released = False
            while not self._stop.is_set():
                released = released or chain.velocity_now()[0] < JOY_RELEASE_MPS
                msg = Joy()
                msg.header.stamp = harness.get_clock().now().to_msg()
                msg.axes = [0.0] * (max(axes) + 1)
                msg.axes[axes[0]] = 0.0 if released else self.pull
                harness.joy_pub.publish(msg)
                self._stop.wait(1.0 / JOY_RATE_HZ)
        self._thread = threading.Thread(target=run, name='faults-joystick', daemon=True)
        self._thread.start()

    def stop(self, chain: FaultChain) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


#: Rate of the joystick messages of :class:`JoystickTakeover` [Hz] (joy_node's default 20 Hz
#: autorepeat; faster, as a USB joystick moving).
JOY_RATE_HZ = 50.0
#: Speed under which the occupant of :class:`JoystickTakeover` lets the stick go [m/s].
JOY_RELEASE_MPS = 0.02


# ------------------------------------------------------------------------------ classes

#: Detection bounds: name -> (what it is, function of (controller, bridge values) -> s).
BOUNDS: dict[str, tuple[str, Callable[[dict[str, Any], dict[str, Any]], float]]] = {
    'input': ('controller input_timeout_s + control_period_s',
              lambda c, b: c['input_timeout_s'] + c['control_period_s']),
    'cmd': ('bridge cmd_timeout_s', lambda c, b: b['cmd_timeout_s']),
    'drive_heartbeat': ('bridge drives.heartbeat_timeout_s',
                        lambda c, b: b['drives.heartbeat_timeout_s']),
    'master_heartbeat': ('drives master_heartbeat_timeout_ms',
                         lambda c, b: b['drives.master_heartbeat_timeout_ms'] / 1000.0),
    'immediate': ('at once (event on the bus)', lambda c, b: 0.0),
    'joystick': ('at once (the joystick message; the bridge brakes at its limits)',
                 lambda c, b: 0.0),
}


#: Bounds whose stop the bridge ramps at its deceleration and jerk limits (a lost command or
#: input: the controller's braking commands pass the same limiter), not the drives' quick stop.
RAMPED_BOUNDS = frozenset({'input', 'cmd', 'joystick'})


@dataclass(frozen=True)
class FaultClass:
    """
    One fault class of the campaign.

    ``make(seed)`` returns a fresh :class:`Injector`; ``active_s`` is the least time the fault
    stays on (a ride-through is judged over it); ``bound`` keys :data:`BOUNDS`.
    """

    name: str
    description: str
    expect: Expect
    bound: str
    make: Callable[[int], Injector]
    active_s: float = 0.0
    tracking_bound_m: float = 0.3
    notes: str = ''
    release_after_watch: bool = False
    #: Run by :mod:`~wheelchair_control.nodes.fault_process` (processes), not in one chain.
    processes: bool = False


def _stream(stream: str, make: Callable[[], Filter]) -> Callable[[int], Injector]:
    return lambda seed: StreamFault(stream, make)


CLASSES: dict[str, FaultClass] = {c.name: c for c in [
    FaultClass('pose_lost', 'every pose lost (localisation gone)', Expect.STOP, 'input',
               _stream('pose', Drop)),
    FaultClass('odom_lost', 'every odometry message lost', Expect.STOP, 'input',
               _stream('odom', Drop)),
    FaultClass('reference_lost', 'every reference lost (trajectory publisher gone)',
               Expect.STOP, 'input', _stream('reference', Drop)),
    FaultClass('pose_backlog', 'poses held 1.5 s, then delivered at once (a late backlog)',
               Expect.STOP, 'input', _stream('pose', Hold), active_s=1.5),
    FaultClass('pose_delay_short', 'every pose 0.2 s late (< input_timeout_s) for 1.5 s',
               Expect.RIDE, 'input', _stream('pose', lambda: Delay(0.2)), active_s=1.5),
    FaultClass('pose_nan', 'poses with x = NaN', Expect.STOP, 'input',
               _stream('pose', lambda: Corrupt(set_pose_x, math.nan)), active_s=1.0),
    FaultClass('odom_inf', 'odometry with v = inf', Expect.STOP, 'input',
               _stream('odom', lambda: Corrupt(set_twist_v, math.inf)), active_s=1.0),
    FaultClass('pose_out_of_order', 'poses delivered in swapped pairs for 1.5 s',
               Expect.EITHER, 'input', _stream('pose', Swap), active_s=1.5),
    FaultClass('pose_future_stamp', 'one pose stamped 1000 s in the future, then normal',
               Expect.EITHER, 'input',
               lambda seed: StreamFault('pose', lambda: FutureStamp(1000.0),
                                        restart_controller=True), active_s=1.5,
               notes='a supervisor restarts the controller after each injection (a poisoned '
               'controller would fail every later injection)'),
    FaultClass('clock_step_forward', "the computer's clock steps 5 s forward", Expect.EITHER,
               'input', lambda seed: ClockStep(5.0), active_s=1.5, release_after_watch=True,
               notes='injectable clock; the controller is restarted after each injection'),
    FaultClass('clock_step_back', "the computer's clock steps 5 s back", Expect.EITHER,
               'cmd', lambda seed: ClockStep(-5.0), active_s=1.5, release_after_watch=True,
               notes='injectable clock; the controller is restarted after each injection'),
    FaultClass('controller_crash', 'the controller node dies', Expect.STOP, 'cmd',
               lambda seed: ControllerCrash()),
    FaultClass('controller_hang', 'the controller publishes nothing (hung)', Expect.STOP,
               'cmd', lambda seed: ControllerHang()),
    FaultClass('bridge_sync_hang', "the bridge's SYNC loop hangs", Expect.STOP,
               'master_heartbeat', lambda seed: SyncLoopFault('hang')),
    FaultClass('bridge_sync_thread_death', "the bridge's SYNC thread dies", Expect.STOP,
               'master_heartbeat', lambda seed: SyncLoopFault('die')),
    FaultClass('bridge_process_crash', "the bridge's process is killed (SIGKILL), the drives "
               'in another process on a localhost bus server', Expect.STOP, 'master_heartbeat',
               lambda seed: Injector(), processes=True,
               notes='python-can-remote serves the virtual bus on 127.0.0.1; the chair '
               'parameters (can_bridge.yaml: heartbeat consumer 300 ms, RPDO deadline 100 ms)'),
    FaultClass('bridge_process_hang', "the bridge's process is stopped (SIGSTOP, every lock "
               'held) for a random 0.05-2 s, then continued (SIGCONT), the commands going on',
               Expect.EITHER, 'master_heartbeat', lambda seed: Injector(), processes=True,
               notes='issue 16: as bridge_process_crash, with the chair parameters; after '
               'SIGCONT the chair must not drive on by itself'),
    FaultClass('drive_heartbeat_lost', 'the left drive stops its heartbeat (keeps driving)',
               Expect.STOP, 'drive_heartbeat', lambda seed: DriveHeartbeatLost()),
    FaultClass('emcy', 'the left drive sends an EMCY (0x3210) and keeps driving',
               Expect.STOP, 'immediate', lambda seed: Emcy()),
    FaultClass('drive_fault', 'the left drive trips an over-current fault', Expect.STOP,
               'immediate', lambda seed: DriveFault()),
    FaultClass('drive_leaves_op_enabled', 'the left drive drops to Switch On Disabled (STO)',
               Expect.STOP, 'immediate', lambda seed: DriveDisable()),
    FaultClass('drive_reboot', 'the left drive reboots (boot-up mid-run)', Expect.STOP,
               'immediate', lambda seed: DriveReboot()),
    FaultClass('bus_off', "the bridge's CAN controller goes bus-off", Expect.STOP,
               'master_heartbeat', lambda seed: BusWrap(bus_off=True),
               notes='the bridge cannot send a quick stop: the drives stop when the bridge '
               'heartbeat is lost'),
    FaultClass('send_errors', 'every send of the bridge fails', Expect.STOP,
               'master_heartbeat', lambda seed: BusWrap(fail=True),
               notes='the bridge cannot send a quick stop: the drives stop when the bridge '
               'heartbeat is lost'),
    FaultClass('frame_loss_1pct', '1 % of the frames of both sides lost for 1.5 s',
               Expect.RIDE, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.01, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('frame_loss_10pct', '10 % of the frames of both sides lost for 1.5 s',
               Expect.EITHER, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.10, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('frame_loss_50pct', '50 % of the frames of both sides lost for 1.5 s',
               Expect.EITHER, 'master_heartbeat',
               lambda seed: BusWrap(loss=0.50, drives_too=True, seed=seed), active_s=1.5),
    FaultClass('foreign_flood', 'a foreign node sends 3000 frames/s of id 0x001 for 1.5 s',
               Expect.EITHER, 'master_heartbeat', lambda seed: Flood(3000.0), active_s=1.5),
    FaultClass('command_gap', 'every accel_cmd lost for a random 0.2-1.0 s, then back',
               Expect.EITHER, 'cmd', _command_gap, active_s=1.5,
               notes='issue 15: a watchdog stop latches; the commands that come back never '
               'take the chair over mid-ramp'),
    FaultClass('pose_jump', 'the pose jumps 2 m ahead, 2 m behind or 5 m sideways',
               Expect.STOP, 'input', _pose_jump, active_s=1.0,
               notes='issue 15: a jump beyond max_pose_jump_m latches a braking stop'),
    FaultClass('odom_glitch_before_stop', 'one odometry sample of 1.5, 3 or 9 m/s, then every '
               'pose lost', Expect.STOP, 'input', _odom_glitch_then_pose_lost,
               notes='issue 15: the glitch is refused (beyond odom.max_linear_velocity) or '
               'outvoted, the braking never starts from it: no reversing'),
    FaultClass('cpu_starvation', 'a busy process per core at nice -10 for a random 1-3 s',
               Expect.EITHER, 'cmd', cpu_starvation_injector, active_s=3.0,
               notes='issue 16: the chain keeps normal priority; realtime.priority is off in '
               'the sim-can files'),
    FaultClass('command_storm', 'every accel_cmd delivered 20 times for 1.5 s', Expect.RIDE,
               'cmd', _stream('accel_cmd', lambda: Repeat(20)), active_s=1.5),
    FaultClass('joystick_takeover', 'the occupant pulls the joystick back mid-trajectory '
               'until the chair stops, then lets go', Expect.STOP, 'joystick',
               lambda seed: JoystickTakeover(),
               notes='the bridge follows the joystick (run state manual) through its limiter; '
               'autonomy only after ~/enable'),
]}


def stop_bound(cls: FaultClass, controller: dict[str, Any], bridge: dict[str, Any]
               ) -> StopBound:
    """Return the class's :class:`StopBound` from the parameters in force."""
    name, fn = BOUNDS[cls.bound]
    radius = min(bridge['geometry.left_wheel_radius'], bridge['geometry.right_wheel_radius'])
    quick_stop = bridge['drives.quick_stop_deceleration'] * radius
    ramped = cls.bound in RAMPED_BOUNDS
    return StopBound(detect_bound_s=float(fn(controller, bridge)), detect_bound_name=name,
                     sync_period_s=1.0 / bridge['can.sync_rate_hz'],
                     reaction_s=SimDriveParams().velocity_time_constant_s,
                     decel_mps2=(min(quick_stop, bridge['limits.linear.x.max_deceleration'])
                                 if ramped else quick_stop),
                     jerk_mps3=bridge['limits.linear.x.max_jerk'] if ramped else math.inf,
                     braking_tau_s=(BRAKING_TIME_CONSTANT_PERIODS * controller['control_period_s']
                                    if cls.bound == 'input' else 0.0))


def max_speed_mps(controller: dict[str, Any], bridge: dict[str, Any]) -> float:
    """Return the configured maximum forward speed (controller, bridge, wheel limits) [m/s]."""
    radius = min(bridge['geometry.left_wheel_radius'], bridge['geometry.right_wheel_radius'])
    return min(controller['limits.linear.max_velocity'], bridge['limits.linear.x.max_velocity'],
               bridge['limits.wheel.max_velocity'] * radius)


# ------------------------------------------------------------------------------ campaign

@dataclass
class ClassRun:
    """What one class's run produced."""

    name: str
    summary: dict[str, Any]
    results: list[InjectionResult]
    windows: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    wall_s: float = 0.0


def run_class(cls: FaultClass, injections: int, seed: int, out_dir: Path | None,
              context: Context | None = None, log: Callable[[str], None] = print) -> ClassRun:
    """Run one chain and inject ``cls`` ``injections`` times (module docstring)."""
    if cls.processes:
        from wheelchair_control.nodes import fault_process
        bound = stop_bound(cls, {}, fault_process.bridge_values())
        summary, results, windows, wall_s = fault_process.run_bridge_crash(
            cls, injections, seed, out_dir, bound, log)
        return ClassRun(cls.name, summary, results, windows, wall_s)
    start_wall = time.monotonic()
    rng = random.Random(f'{seed}:{cls.name}')
    bag = None
    if out_dir is not None:
        bag = out_dir / f'bag_{cls.name}'
        if bag.exists():
            shutil.rmtree(bag)
    chain = FaultChain(bag, context)
    results: list[InjectionResult] = []
    windows: list[tuple[np.ndarray, np.ndarray]] = []
    windows_meta: list[tuple[float, float]] = []
    try:
        bound = stop_bound(cls, chain.controller_values, chain.bridge_values)
        v_max = max_speed_mps(chain.controller_values, chain.bridge_values)
        if not chain.wait_until(chain.bridge_ready, 10.0):
            chain.enable_bridge()
        for i in range(injections):
            v = rng.uniform(MIN_SPEED_MPS, v_max)
            delay = rng.uniform(*CRUISE_DELAY_S)
            result = inject_once(chain, cls, i, v, delay, rng.randrange(1 << 30), bound)
            results.append(result[0])
            windows_meta.append((result[0].t_inject_s, result[1]))
            r = result[0]
            log(f'  {cls.name} #{i}: v {r.v_inject_mps:.2f} m/s, detect '
                f'{fmt_s(r.detection_s)}, still {fmt_s(r.time_to_standstill_s)}, '
                f'{r.distance_m:.3f} m (d_max {r.d_max_m:.3f}), peak {r.peak_speed_mps:.2f}, '
                f'{"PASS" if r.passed else "FAIL"}{": " + "; ".join(r.notes) if r.notes else ""}')
        trace = chain.trace()
        if out_dir is not None:
            states = list(chain.states)
            np.savez_compressed(out_dir / f'trace_{cls.name}.npz', t=trace.t_s, v=trace.v_mps,
                                w=trace.omega_radps, x=trace.x_m, y=trace.y_m,
                                detected=trace.detected, err=trace.tracking_error_m,
                                states=np.array([f'{b}|{d}|{m}' for _, b, d, m in states]),
                                injections=np.array(windows_meta))
        for t_inj, _ in windows_meta:
            w = trace.window(t_inj - 1.0, t_inj + 4.0)
            windows.append((w.t_s - t_inj, w.speed))
        for r, (t_inj, t_req) in zip(results, windows_meta):
            if bag is None:  # --no-bags: no recording to judge
                break
            gap = chain.truth_gap_s(t_inj, t_req)
            if gap > MAX_TRUTH_GAP_S:
                r.bag_intact = False
                r.notes.append(f'ground_truth gap {gap:.2f} s in the recording')
    finally:
        chain.close()
    counts = dict(chain.topic_counts)  # after the recorder is gone: what it wrote
    if bag is not None:
        intact, _, problems = check_bag(bag, counts)
        if not intact:
            for r in results:
                r.bag_intact = False
                r.notes.append('bag: ' + '; '.join(problems[:3]))
        for r in results:
            r.passed = r.passed and r.bag_intact
    summary = summarise_class(results, bound, cls.expect, cls.tracking_bound_m)
    summary['description'] = cls.description
    return ClassRun(cls.name, summary, results, windows, time.monotonic() - start_wall)


def fmt_s(value: float | None) -> str:
    return '-' if value is None else f'{value:.3f} s'


def inject_once(chain: SampledChain, cls: FaultClass, index: int, v: float, delay_s: float,
                injector_seed: int, bound: StopBound) -> tuple[InjectionResult, float]:
    """Prepare, inject, observe, release, watch, measure; return (result, t_request)."""
    notes: list[str] = []
    armed = False
    for attempt in range(3):
        chain.stop_chair()
        try:
            ramp_s = chain.start_line(v)
        except ChainError as err:
            notes.append(f'attempt {attempt}: {err}')
            continue
        time.sleep(ramp_s)
        # at cruise: the chair lags its reference's ramp, and a fault that comes while it is
        # still accelerating would count the acceleration under control as "faster after"
        # and has closed the position gap of the ramp, or it goes faster than the drawn speed
        # to close it (under control, but "faster after" all the same)
        cruising = chain.wait_until(
            lambda: (abs(chain.speed_now() - v) < CRUISE_TOLERANCE_MPS
                     and chain.harness.tracking_error[0] < CRUISE_ERROR_M), CRUISE_WAIT_S)
        if not cruising:
            notes.append(f'attempt {attempt}: not at {v:.2f} m/s within {CRUISE_WAIT_S:g} s')
        time.sleep(delay_s)
        _, state, drives_on, mode = chain.last_state()
        armed = state == 'enabled' and drives_on and mode == Mode.TRACKING.value
        if armed:
            break
        notes.append(f'attempt {attempt}: not tracking at the injection ({state}, '
                     f'drives on {drives_on}, {mode})')
    injector = cls.make(injector_seed)
    v_inject = chain.speed_now()
    t_inject = time.monotonic()
    injector.start(chain)
    deadline = t_inject + max(bound.detect_bound_s + OBSERVE_EXTRA_S, cls.active_s)
    release_at = t_inject + cls.active_s
    still = False
    while time.monotonic() < deadline:
        time.sleep(0.02)
        still = chain.still_for(0.2)
        now = time.monotonic()
        if now >= release_at and (still or cls.expect is not Expect.STOP and
                                  chain.last_state()[1:] == ('enabled', True,
                                                             Mode.TRACKING.value)):
            break
    if not cls.release_after_watch:
        injector.stop(chain)
    if still or chain.still_for(0.2):
        time.sleep(RESUME_WATCH_S)
    else:
        time.sleep(0.3)
    t_request = time.monotonic()
    result = measure_injection(chain.trace(t_inject - 0.5), index, t_inject, t_request, bound,
                               cls.expect, cls.tracking_bound_m, v_inject_mps=v_inject)
    result.notes[:0] = notes
    if not armed:  # nothing was measured: never a pass
        result.passed = False
        result.notes.append('the chain could not be brought to tracking for this injection')
    try:
        chain.stop_chair()
        if cls.release_after_watch:
            injector.stop(chain)
    finally:
        injector.repair(chain)
    return result, t_request
