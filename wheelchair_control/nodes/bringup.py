"""
``wheelchair-bringup``: the nodes of a simulation in one process on one executor, without launch.

::

    wheelchair-bringup sim [--params FILE.yaml ...] [--record OUT] [--json OUT]
                           [--controller itc|ktc] [--seed N] [--realtime] [--force]
                           [--plan FILE.yaml]

runs ``trajectory_publisher``, ``controller`` and a platform back-end (``sim``:
``sim_platform``) with the params files (default: the simulation files in ``config/``: the
paper's line-then-circle scenario with ITC); the trajectory starts at once (``wait_for_start``
is overridden).  By default the platform runs in lockstep and publishes ``/clock`` (the others
use ``use_sim_time``), so the run is deterministic and faster than real time; ``--realtime``
runs on the wall clock.  The controller's ``pose`` is the platform's ``ground_truth``.

``--plan FILE.yaml`` (a list of ``[x, y]`` or ``[x, y, yaw]`` points of C, like
``config/paths/waypoints_sample.yaml``) publishes that path once on ``plan`` (``nav_msgs/Path``
in the reference's frame, as Nav2's planner would), the chair starting at rest at its first
point, then starts the trajectory publisher on it and runs it to the end.  The metrics then
add ``max_lateral_error`` against the path: the largest distance from the chair's C point
(``base_link``, the point the path is planned for) to the polyline of the points, over the
same steps as the other metrics (``tracking_max_lateral_error`` keeps the G-point figure).

``--record OUT`` writes every topic seen to a rosbag2 directory (MCAP storage, Jazzy) and
``OUT/params.yaml``, the parameters the nodes ran with (for replay through ``ControlLoop``).
The run stops when the trajectory ends and prints the paper's metrics computed from the topics
it saw (``accel_cmd``, ``ground_truth``, ``reference``); ``--json OUT`` writes them in the
schema of ``wheelchair-sim``.  Existing outputs are never overwritten unless ``--force``.

Back-ends: :data:`BACKENDS` maps a subcommand to a function that builds the platform-side
nodes from the :class:`Bringup` (resolved parameters and options; a back-end sees it as the
:class:`~wheelchair_control.nodes.backend.BackendSetup` it needs, so that the back-ends'
modules do not import this one).  ``sim-can``
(:mod:`wheelchair_control.nodes.sim_can`) replaces ``sim_platform`` with the real CAN bridge,
simulated CiA 402 drives on a virtual bus and the chair their wheels move: the chain a chair
runs.  It always runs on the wall clock (the bridge's SYNC does), and its default files add
``config/controller_sim_can.yaml`` to the simulation files.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import gc
import importlib
import json
import math
from pathlib import Path
import shutil
import sys
import time
from typing import Any, Callable, Sequence

from nav_msgs.msg import Path as PathMsg
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.control_loop import reference_at
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.errors import TrajectoryError
from wheelchair_control.core.metrics import tracking_metrics, TrackingMetrics
from wheelchair_control.core.param_specs import NODE_SPECS
from wheelchair_control.core.params import params_for_node, write_params_file
from wheelchair_control.core.path_reference import load_waypoints, PathPose, polyline_distance
from wheelchair_control.core.runner import control_period
from wheelchair_control.core.scenarios import get_scenario
from wheelchair_control.core.simulate import step_count
from wheelchair_control.nodes import conversions as conv
from wheelchair_control.nodes.backend import Backend, BackendSetup, SIM_PARAMS_FILES
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.sim_can import build_sim_can_backend
from wheelchair_control.nodes.sim_platform import SimPlatform
from wheelchair_control.nodes.trajectory_publisher import State, TrajectoryPublisher

#: Added to the defaults by back-ends that run through a real bus (see the file's comment).
BUS_PARAMS_FILES = {'sim-can': ('controller_sim_can.yaml',)}
#: Back-ends that can only run on the wall clock.
REALTIME_BACKENDS = frozenset({'sim-can'})
#: Name of the params file written into a recorded bag directory.
PARAMS_FILE_NAME = 'params.yaml'
#: Exit statuses.
EXIT_ERROR = 2
#: Wall-time a pose waits for its inputs in lockstep (the sim clock stands still meanwhile) [s].
LOCKSTEP_SYNC_WAIT_S = 1.0
#: How often the recorder looks for new topics [s].
DISCOVERY_PERIOD_S = 0.25
#: Spins after the end, so that the last messages reach the recorder.
DRAIN_SPINS = 20


def default_params_files() -> list[Path]:
    """Return the simulation params files of ``config/``."""
    return [config_dir() / name for name in SIM_PARAMS_FILES]


# -- metrics from topics

@dataclass
class TopicSamples:
    """
    What a run published, keyed by stamp in integer nanoseconds, for the metrics.

    Feed it ``accel_cmd``, ``ground_truth`` (the true pose of C) and ``reference`` messages
    (:meth:`add`); :meth:`metrics` pairs each command with the true pose of the same stamp and
    the reference at that stamp (``reference_at``: exact in lockstep, moved along its arc in
    real time), as ``core.simulate`` records one row per control step.  ``arrival_s`` holds
    when each command arrived (``time.monotonic()`` [s]): through a bus each acceleration acts
    from its arrival (for the time to the next command's stamp, what an early next command cut
    short carried into it), so these gaps, not the stamps, show a late command.
    """

    accel: dict[int, tuple[float, float]] = field(default_factory=dict)
    arrival_s: dict[int, float] = field(default_factory=dict)
    truth: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    reference: dict[int, tuple[float, float, float, float, float]] = field(default_factory=dict)

    def add(self, topic: str, msg: Any) -> None:
        """Take one message of ``accel_cmd``, ``ground_truth`` or ``reference`` (by suffix)."""
        name = topic.rsplit('/', 1)[-1]
        if name not in ('accel_cmd', 'ground_truth', 'reference'):
            return
        stamp = conv.stamp_to_ns(msg.header.stamp)
        if name == 'accel_cmd':
            command = conv.accel_to_command(msg)[1]
            self.accel[stamp] = (command.v_dot, command.omega_dot)
            self.arrival_s.setdefault(stamp, time.monotonic())
        elif name == 'ground_truth':
            self.truth[stamp] = conv.odometry_to_pose_args(msg)[1:]
        else:
            self.reference[stamp] = conv.odometry_to_reference_args(msg)[1:]

    def rows(self, a_m: float, window_s: float | None = None) -> np.ndarray:
        """
        Return one row per command with a true pose of its stamp, from the first command.

        Columns: t [s] from the first command, reference G x, y, theta, platform G x, y,
        theta, v_dot, omega_dot.  Only commands less than ``window_s`` after the first.
        """
        ref_stamps = sorted(self.reference)
        out: list[tuple[float, ...]] = []
        stamps = sorted(self.accel)
        first = stamps[0] if stamps else 0
        for stamp in stamps:
            if window_s is not None and (stamp - first) / 1e9 >= window_s:
                break
            if stamp not in self.truth:
                continue  # a braking command between states
            i = int(np.searchsorted(ref_stamps, stamp, side='right')) - 1
            if i < 0:
                continue
            x, y, theta, v, w = self.reference[ref_stamps[i]]
            ref = reference_at(stamp / 1e9, ref_stamps[i] / 1e9, x, y, theta, v, w, a_m)
            xc, yc, th = self.truth[stamp]
            out.append(((stamp - first) / 1e9, ref.x, ref.y, ref.theta,
                        xc + a_m * math.cos(th), yc + a_m * math.sin(th), th,
                        *self.accel[stamp]))
        return np.array(out, dtype=float).reshape(-1, 9)

    def metrics(self, a_m: float, window_s: float | None = None) -> TrackingMetrics:
        """Return the paper's metrics of :meth:`rows`."""
        rows = self.rows(a_m, window_s)
        if len(rows) == 0:
            raise RuntimeError('no command was paired with a pose and a reference')
        return tracking_metrics(rows[:, 0], rows[:, 1:4], rows[:, 4:7], rows[:, 7:9])


def metrics_window_s(duration_s: float, dt_s: float) -> float:
    """Return the window after the first command that holds the core simulator's steps [s]."""
    return (step_count(duration_s, dt_s) - 0.5) * dt_s


# -- recording

def message_class(type_name: str) -> type:
    """Return the message class of ``'pkg/msg/Name'``."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class BagRecorder(Node):
    """
    Subscribes to every topic it discovers; writes them to a bag and/or feeds a callback.

    Parameters
    ----------
    writer:
        An open ``rosbags.rosbag2.Writer`` or ``None`` (no recording).
    on_message:
        Called with (topic, message) for every message.

    """

    def __init__(self, writer: Any | None, on_message: Callable[[str, Any], None],
                 known: dict[str, tuple[str, bool]] | None = None, **kwargs: Any) -> None:
        super().__init__('bringup_recorder', **kwargs)
        self._writer = writer
        self._on_message = on_message
        self._connections: dict[str, Any] = {}
        self._subscribed: set[str] = set()
        self.messages = 0
        self._typestore = None
        if writer is not None:
            from rosbags.typesys import get_typestore, Stores
            self._typestore = get_typestore(Stores.ROS2_JAZZY)
        for topic, (type_name, transient) in (known or {}).items():
            self._subscribe(topic, type_name, transient, ReliabilityPolicy.RELIABLE)
        self.discover()
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)

    def discover(self) -> None:
        """Subscribe to the topics that appeared since the last call."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscribed or len(types) != 1:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            offered = publishers[0].qos_profile
            reliability = (offered.reliability
                           if offered.reliability == ReliabilityPolicy.BEST_EFFORT
                           else ReliabilityPolicy.RELIABLE)
            self._subscribe(topic, types[0],
                            offered.durability == DurabilityPolicy.TRANSIENT_LOCAL, reliability)

    def _subscribe(self, topic: str, type_name: str, transient: bool,
                   reliability: ReliabilityPolicy) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            return
        if self._writer is not None:
            assert self._typestore is not None
            if type_name not in self._typestore.types:
                return
            self._connections[topic] = self._writer.add_connection(
                topic, type_name, typestore=self._typestore)
        qos = QoSProfile(depth=1 if transient else 1000, reliability=reliability,
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                                     else DurabilityPolicy.VOLATILE))
        self._subscribed.add(topic)
        self.create_subscription(cls, topic, self._callback(topic), qos)

    def _callback(self, topic: str) -> Callable[[Any], None]:
        def receive(msg: Any) -> None:
            self.messages += 1
            if self._writer is not None:
                self._writer.write(self._connections[topic],
                                   self.get_clock().now().nanoseconds,
                                   serialize_message(msg))
            self._on_message(topic, msg)
        return receive


#: The topics of the simulation bring-up (name -> (type, transient local)); the recorder
#: subscribes to them before the nodes start, so that it sees their first messages.
SIM_TOPICS: dict[str, tuple[str, bool]] = {
    '/reference': ('nav_msgs/msg/Odometry', False),
    '/reference_path': ('nav_msgs/msg/Path', True),
    '/trajectory_publisher/finished': ('std_msgs/msg/Bool', True),
    '/accel_cmd': ('geometry_msgs/msg/AccelStamped', False),
    '/controller/velocity_target': ('geometry_msgs/msg/TwistStamped', False),
    '/controller/tracking_error': ('geometry_msgs/msg/Vector3Stamped', False),
    '/controller/adaptation': ('std_msgs/msg/Float64MultiArray', False),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', False),
    '/odom': ('nav_msgs/msg/Odometry', False),
    '/ground_truth': ('nav_msgs/msg/Odometry', False),
    '/joint_states': ('sensor_msgs/msg/JointState', False),
    '/clock': ('rosgraph_msgs/msg/Clock', False),
}


# -- the bring-up

@dataclass
class Bringup:
    """
    A resolved bring-up: options and the parameters of every node, ready to build nodes.

    ``params`` maps node name to its resolved values; ``overrides`` to the extra ROS
    parameters given to that node (``use_sim_time``, lockstep settings).
    """

    backend: str
    params: dict[str, dict[str, Any]]
    overrides: dict[str, dict[str, Any]]
    params_files: list[Path]
    realtime: bool
    default_files: bool
    plan: list[PathPose] | None = None

    def parameters(self, node: str) -> list[Parameter]:
        """Return the parameter overrides of ``node``: resolved values and the extras."""
        values = dict(self.params.get(node, {}))
        values.update(self.overrides.get(node, {}))
        return [Parameter(name, value=value) for name, value in values.items()]


def resolve(backend: str, params_files: Sequence[str | Path] = (), controller_type: str | None
            = None, seed: int | None = None, realtime: bool = False,
            plan: str | Path | None = None) -> Bringup:
    """
    Return the :class:`Bringup` of the params files (default: :func:`default_params_files`).

    ``plan``: a waypoints file to publish on ``plan`` (module docstring).  Raises
    :class:`ConfigError` naming the parameter (or the plan file) for a bad value.
    """
    poses = None
    if plan is not None:
        try:
            poses = load_waypoints(plan)
        except TrajectoryError as err:
            raise ConfigError(f'--plan: {err}') from err
    default = not params_files
    files = [Path(p) for p in params_files] if params_files else default_params_files()
    if default:
        files += [config_dir() / name for name in BUS_PARAMS_FILES.get(backend, ())]
    realtime = realtime or backend in REALTIME_BACKENDS
    params: dict[str, dict[str, Any]] = {}
    for node, spec in NODE_SPECS.items():
        values = params_for_node(files, node)
        if node == 'controller' and controller_type is not None:
            values['controller_type'] = controller_type
        if node == 'trajectory_publisher':
            # the bring-up run starts at once (with a plan: once the plan has arrived)
            values['wait_for_start'] = poses is not None
        if node == 'sim_platform':
            if seed is not None:
                values['seed'] = seed
            values['lockstep'] = not realtime
            values['publish_clock'] = not realtime
            values['duration_s'] = 0.0
            if poses is not None:
                first, second = poses[0], poses[1]
                yaw = first.yaw if first.yaw is not None else math.atan2(
                    second.y - first.y, second.x - first.x)
                values['initial_pose'] = [first.x, first.y, yaw]
        params[node] = spec.resolve(values)
    control_period(params)
    sim_time = not realtime
    overrides = {'controller': {'use_sim_time': sim_time},
                 'trajectory_publisher': {'use_sim_time': sim_time},
                 'sim_platform': {}}
    if sim_time:
        overrides['controller']['sync_wait_s'] = max(params['controller']['sync_wait_s'],
                                                     LOCKSTEP_SYNC_WAIT_S)
    return Bringup(backend, params, overrides, files, realtime, default, poses)


def build_sim_backend(bringup: BackendSetup, context: Context | None = None) -> list[Node]:
    """Build the ``sim`` back-end: ``sim_platform``."""
    return [SimPlatform(context=context, parameter_overrides=bringup.parameters('sim_platform'))]


#: Platform back-ends by subcommand: ``(bringup, context) -> nodes`` that stand for the chair.
#: A back-end's nodes must publish ``ground_truth`` (the controller's pose) and ``odom``, and
#: follow ``accel_cmd``; they are destroyed in the order given.
BACKENDS: dict[str, Backend] = {
    'sim': build_sim_backend, 'sim-can': build_sim_can_backend}


@dataclass
class RunResult:
    """What a bring-up run measured."""

    metrics: TrackingMetrics
    samples: TopicSamples
    messages: int
    wall_s: float
    sim_s: float
    #: With a plan: the largest distance of C from the path's polyline [m] (module docstring).
    path_lateral_error_m: float | None = None


class PlanPublisher(Node):
    """Publishes a path once on ``plan`` when a subscriber has matched, as a planner would."""

    def __init__(self, poses: Sequence[PathPose], frame_id: str, **kwargs: Any) -> None:
        super().__init__('bringup_planner', **kwargs)
        self.poses = list(poses)
        self.frame_id = frame_id
        self.sent = 0
        self._pub = self.create_publisher(PathMsg, 'plan', 10)

    def publish_when_matched(self) -> bool:
        """Publish the path if it has not been and someone listens; return True once sent."""
        if self.sent == 0 and self._pub.get_subscription_count() > 0:
            self.publish(self.poses)
        return self.sent > 0

    def publish(self, poses: Sequence[PathPose]) -> None:
        """Publish ``poses`` on ``plan`` now."""
        stamp = self.get_clock().now().to_msg()
        self._pub.publish(conv.poses_to_path(poses, stamp, self.frame_id))
        self.sent += 1


def path_lateral_error(samples: TopicSamples, poses: Sequence[PathPose],
                       window_s: float | None = None) -> float:
    """
    Return the largest distance [m] of the chair's C point from the polyline of ``poses``.

    Over the true poses stamped with a command, from the first command on (``window_s``: as
    :meth:`TopicSamples.rows`).
    """
    stamps = sorted(samples.accel)
    if not stamps:
        raise RuntimeError('no command was published')
    first = stamps[0]
    points = [samples.truth[s][:2] for s in stamps if s in samples.truth
              and (window_s is None or (s - first) / 1e9 < window_s)]
    polyline = np.array([(p.x, p.y) for p in poses])
    return float(np.max(polyline_distance(polyline, np.array(points))))


def build_nodes(bringup: Bringup, context: Context | None = None
                ) -> tuple[TrajectoryPublisher, Controller, list[Node]]:
    """
    Build the back-end, then the trajectory publisher and the controller (pose := ground_truth).

    The back-end comes first so that the platform is ready (a CAN bridge configured and its
    drives enabled) before the reference starts to move.
    """
    backend = BACKENDS[bringup.backend](bringup, context)
    try:
        trajectory = TrajectoryPublisher(
            context=context, parameter_overrides=bringup.parameters('trajectory_publisher'),
            cli_args=['--ros-args', '-r', 'pose:=ground_truth'])
        controller = Controller(context=context,
                                parameter_overrides=bringup.parameters('controller'),
                                cli_args=['--ros-args', '-r', 'pose:=ground_truth'])
    except Exception:
        for node in backend:
            node.destroy_node()
        raise
    return trajectory, controller, backend


def settle(executor: Executor, node: Node, settle_s: float, deadline_mono_s: float) -> None:
    """
    Spin until ``node``'s clock has run ``settle_s`` seconds on, or stands still.

    In lockstep the platform stops ``/clock`` once the chair stands still after the end
    (:class:`~wheelchair_control.core.lockstep.FinishWatch`): a clock that has not moved for
    :data:`LOCKSTEP_SYNC_WAIT_S` of wall time ends the wait.
    """
    clock = node.get_clock()
    ended_ns = last_ns = clock.now().nanoseconds
    moved_at = time.monotonic()
    while last_ns - ended_ns < settle_s * 1e9:
        now = time.monotonic()
        if now > deadline_mono_s:
            raise TimeoutError("the chair did not settle before the run's time-out")
        if now - moved_at > LOCKSTEP_SYNC_WAIT_S:
            return
        executor.spin_once(timeout_sec=0.05)
        if clock.now().nanoseconds != last_ns:
            last_ns, moved_at = clock.now().nanoseconds, time.monotonic()


def run(bringup: Bringup, record: Path | None = None, timeout_s: float = 600.0,
        executor: Executor | None = None, context: Context | None = None,
        during: Callable[[TrajectoryPublisher, PlanPublisher | None], None] | None = None,
        settle_s: float = 0.0) -> RunResult:
    """
    Run the nodes on one executor until the trajectory ends; return the metrics.

    rclpy must be initialised (``context``: the one to use, default the global one; the
    ``executor`` must belong to it; default a ``SingleThreadedExecutor``, shut down at the
    end).  Not rclpy's experimental ``EventsExecutor``: in rclpy 7.1.6 a publish from another
    thread of the process (the simulated chair's physics, the bridge's feedback) can deadlock
    with it (GIL against its listener mutex, seen here in ``bench/bench_can.py``).
    ``record``: the bag directory to write (must not exist).  ``during``: called after every
    spin with the trajectory publisher and the plan publisher (tests: a replan mid-run).
    ``settle_s``: after the end the nodes run on for so many seconds of their clock (the
    samples then show where the chair comes to rest, not where it was as the reference ended).
    """
    own_executor = executor is None
    executor = executor or SingleThreadedExecutor(context=context)
    samples = TopicSamples()
    writer = None
    if record is not None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(record, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
    nodes: list[Node] = []
    trajectory_duration = make_trajectory(bringup.params['trajectory_publisher']).duration_s
    dt = bringup.params['controller']['control_period_s']
    # What the process holds now (a test session's modules and data, say) is not scanned by
    # the collector again during the run: a full collection of it stops every thread of a
    # wall-clock run (the chair's physics, the bridge) for tens of milliseconds.
    gc.collect()
    gc.freeze()
    try:
        recorder = BagRecorder(writer, samples.add, SIM_TOPICS, context=context,
                               parameter_overrides=[
                                   Parameter('use_sim_time', value=not bringup.realtime)])
        nodes.append(recorder)
        trajectory, controller, backend = build_nodes(bringup, context)
        nodes += [trajectory, controller, *backend]
        planner = None
        if bringup.plan is not None:
            planner = PlanPublisher(bringup.plan, bringup.params['trajectory_publisher'][
                'frame_id'], context=context)
            nodes.append(planner)
        for node in nodes:
            executor.add_node(node)
        start = time.monotonic()
        while not trajectory.finished:
            if time.monotonic() - start > timeout_s:
                raise TimeoutError(f'the trajectory did not end within {timeout_s:g} s')
            executor.spin_once(timeout_sec=0.05)
            if (planner is not None and planner.publish_when_matched() and trajectory.plans
                    and trajectory.state is State.WAITING):
                ok, message = trajectory.start()
                if not ok and message != 'no clock yet':
                    raise RuntimeError(f'the trajectory publisher did not start: {message}')
            if during is not None:
                during(trajectory, planner)
        settle(executor, trajectory, settle_s, start + timeout_s)
        for _ in range(DRAIN_SPINS):
            executor.spin_once(timeout_sec=0.01)
        wall = time.monotonic() - start
        sim = trajectory.trajectory.duration_s
        messages = recorder.messages
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        if own_executor:
            executor.shutdown()
        gc.unfreeze()
        if writer is not None:
            writer.close()
            assert record is not None
            write_params_file(record / PARAMS_FILE_NAME, {
                node: dict(values, **bringup.overrides.get(node, {}))
                for node, values in bringup.params.items()},
                'The parameters the nodes of this recording ran with (wheelchair-bringup).')
    a_m = bringup.params['controller']['geometry.a_m']
    if bringup.plan is not None:
        # the path's own duration (and any replan's): the window runs to the last command
        window = None
    else:
        window = metrics_window_s(trajectory_duration, dt)
    metrics = samples.metrics(a_m, window)
    path_error = (path_lateral_error(samples, bringup.plan, window)
                  if bringup.plan is not None else None)
    return RunResult(metrics, samples, messages, wall, sim, path_error)


def result_json(bringup: Bringup, controller_type: str, seed: int,
                metrics: TrackingMetrics, path_lateral_error_m: float | None = None
                ) -> dict[str, Any]:
    """Return the ``wheelchair-sim`` JSON schema for one run (one seed)."""
    entry = metrics.as_dict()
    if path_lateral_error_m is not None:
        entry['tracking_max_lateral_error'] = entry['max_lateral_error']
        entry['max_lateral_error'] = path_lateral_error_m
    per_seed = dict(entry, seed=seed)
    keys = ('mse_x', 'mse_y', 'mse_theta', 'max_lateral_error', 'rms_accel', 'final_pose_error')
    result = {k: entry[k] for k in keys}
    if path_lateral_error_m is not None:
        result['tracking_max_lateral_error'] = entry['tracking_max_lateral_error']
    result['per_seed'] = [per_seed]
    scenario = get_scenario('paper-table1')
    paper = dict(scenario.paper) if bringup.default_files else {}
    if bringup.plan is not None:
        paper = {}
    return {'scenario': ('plan' if bringup.plan is not None else
                         scenario.name if bringup.default_files else 'custom'),
            'dt': bringup.params['controller']['control_period_s'], 'seeds': [seed],
            'results': {controller_type: result}, 'paper': paper}


def _refuse_existing(path: Path | None, force: bool, what: str) -> None:
    if path is None or not path.exists():
        return
    if not force:
        raise FileExistsError(f'{what} {str(path)!r} exists; use --force to replace it')
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog='wheelchair-bringup', description=__doc__.split(
        '\n\n')[0].strip(), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('backend', choices=sorted(BACKENDS), help='platform back-end')
    parser.add_argument('--params', action='append', default=[], metavar='FILE.yaml',
                        help='params file (repeatable; default: the config/ sim files)')
    parser.add_argument('--record', type=Path, metavar='OUT', help='rosbag2 directory to write')
    parser.add_argument('--json', type=Path, metavar='OUT', help='metrics JSON to write')
    parser.add_argument('--controller', choices=('itc', 'ktc'), help='controller_type')
    parser.add_argument('--seed', type=int, help='seed of the simulated platform')
    parser.add_argument('--realtime', action='store_true', help='run on the wall clock')
    parser.add_argument('--force', action='store_true', help='replace existing outputs')
    parser.add_argument('--plan', type=Path, metavar='FILE.yaml',
                        help='waypoints ([x, y] or [x, y, yaw]) to publish on plan and follow')
    parser.add_argument('--timeout', type=float, default=600.0, metavar='S',
                        help='give up after this wall time [s]')
    own, _ = _split_ros_args(sys.argv[1:] if argv is None else list(argv))
    return parser.parse_args(own)


def _split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``wheelchair-bringup``; return the exit status."""
    args = parse_args(argv)
    try:
        bringup = resolve(args.backend, args.params, args.controller, args.seed, args.realtime,
                          args.plan)
        _refuse_existing(args.record, args.force, 'bag')
        _refuse_existing(args.json, args.force, 'file')
    except (ConfigError, FileExistsError) as err:
        print(f'wheelchair-bringup: {err}', file=sys.stderr)
        return EXIT_ERROR
    controller_type = bringup.params['controller']['controller_type']
    seed = bringup.params['sim_platform']['seed']
    rclpy.init(args=_split_ros_args(sys.argv[1:] if argv is None else list(argv))[1] or None)
    try:
        result = run(bringup, args.record, args.timeout)
    except (ConfigError, TimeoutError) as err:
        print(f'wheelchair-bringup: {err}', file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()
    m = result.metrics
    print(f'{controller_type.upper()} seed {seed}, {m.samples} steps, '
          f'{result.sim_s:.1f} s simulated in {result.wall_s:.1f} s wall')
    print(f'  MSE x {m.mse_x:.3e} m^2  y {m.mse_y:.3e} m^2  theta {m.mse_theta:.3e} rad^2')
    print(f'  max lateral error {m.max_lateral_error:.3f} m, RMS accel '
          f'{m.rms_accel[0]:.3f} m/s^2, {m.rms_accel[1]:.3f} rad/s^2')
    if result.path_lateral_error_m is not None:
        print(f'  max lateral error of C from the path {result.path_lateral_error_m:.3f} m')
    if args.record is not None:
        print(f'  recorded {result.messages} messages to {args.record}')
    if args.json is not None:
        args.json.write_text(json.dumps(result_json(
            bringup, controller_type, seed, m, result.path_lateral_error_m), indent=2) + '\n',
            encoding='utf-8')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
