"""
Write rosbag2 bags ROS-free with rosbags: simulated runs, and Humble-format copies.

:func:`write_messages` writes ``(topic, msgtype, log_ns, message)`` tuples to a new bag (MCAP
or sqlite3 storage, rosbag2 version 9 as Jazzy writes).  :func:`sim_run_messages` turns a
core closed-loop simulation into the topics that ``wheelchair-bringup sim --record`` records,
for tests, benchmarks and the calibration bags.  :func:`make_humble_format` rewrites a
sqlite3 bag in the layout ROS 2 Humble writes (metadata version 5, no type hashes, sqlite
schema 3) so the reader can be tested on it.  Existing outputs are never overwritten.
"""

from __future__ import annotations

import math
from pathlib import Path
import sqlite3
from typing import Any, Iterable, Iterator

import numpy as np

from wheelchair_control.core.simulate import COLUMN, SimResult
from wheelchair_control.offline.bag_reader import (ACCEL_STAMPED, FLOAT64_ARRAY, ODOMETRY,
                                                   TWIST_STAMPED, VECTOR3_STAMPED)
from wheelchair_control.offline.errors import OutputExistsError
import yaml

Message = tuple[str, str, int, Any]


def typestore() -> Any:
    """Return the Jazzy typestore."""
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


class MessageFactory:
    """Build the few Jazzy messages the tools use, from plain numbers (SI units)."""

    def __init__(self) -> None:
        self.store = typestore()
        t = self.store.types
        self._time = t['builtin_interfaces/msg/Time']
        self._header = t['std_msgs/msg/Header']
        self._point = t['geometry_msgs/msg/Point']
        self._quat = t['geometry_msgs/msg/Quaternion']
        self._vec = t['geometry_msgs/msg/Vector3']
        self._pose = t['geometry_msgs/msg/Pose']
        self._pose_cov = t['geometry_msgs/msg/PoseWithCovariance']
        self._twist = t['geometry_msgs/msg/Twist']
        self._twist_cov = t['geometry_msgs/msg/TwistWithCovariance']
        self._odom = t[ODOMETRY]
        self._accel = t[ACCEL_STAMPED]
        self._accel_body = t['geometry_msgs/msg/Accel']
        self._twist_stamped = t[TWIST_STAMPED]
        self._vec_stamped = t[VECTOR3_STAMPED]
        self._multi = t[FLOAT64_ARRAY]
        self._layout = t['std_msgs/msg/MultiArrayLayout']
        self._zeros36 = np.zeros(36)

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        """Return a header at ``stamp_ns`` [ns]."""
        return self._header(self._time(int(stamp_ns // 1_000_000_000),
                                       int(stamp_ns % 1_000_000_000)), frame_id)

    def odometry(self, stamp_ns: int, x: float, y: float, theta: float, v: float,
                 omega: float, frame_id: str = 'odom', child: str = 'base_link') -> Any:
        """Return a nav_msgs/Odometry: planar pose, and twist (v, omega) in the child frame."""
        half = 0.5 * theta
        pose = self._pose(self._point(float(x), float(y), 0.0),
                          self._quat(0.0, 0.0, math.sin(half), math.cos(half)))
        twist = self._twist(self._vec(float(v), 0.0, 0.0), self._vec(0.0, 0.0, float(omega)))
        return self._odom(self.header(stamp_ns, frame_id), child,
                          self._pose_cov(pose, self._zeros36),
                          self._twist_cov(twist, self._zeros36))

    def accel(self, stamp_ns: int, v_dot: float, omega_dot: float,
              frame_id: str = 'base_link') -> Any:
        """Return a geometry_msgs/AccelStamped: linear.x = v_dot, angular.z = omega_dot."""
        return self._accel(self.header(stamp_ns, frame_id), self._accel_body(
            self._vec(float(v_dot), 0.0, 0.0), self._vec(0.0, 0.0, float(omega_dot))))

    def twist(self, stamp_ns: int, v: float, omega: float, frame_id: str = 'base_link') -> Any:
        """Return a geometry_msgs/TwistStamped."""
        return self._twist_stamped(self.header(stamp_ns, frame_id), self._twist(
            self._vec(float(v), 0.0, 0.0), self._vec(0.0, 0.0, float(omega))))

    def vector(self, stamp_ns: int, x: float, y: float, z: float,
               frame_id: str = 'base_link') -> Any:
        """Return a geometry_msgs/Vector3Stamped."""
        return self._vec_stamped(self.header(stamp_ns, frame_id),
                                 self._vec(float(x), float(y), float(z)))

    def float_array(self, values: Iterable[float]) -> Any:
        """Return a std_msgs/Float64MultiArray with no layout."""
        return self._multi(self._layout([], 0), np.asarray(list(values), dtype=float))


def _refuse_existing(path: Path, force: bool) -> None:
    if path.exists():
        if not force:
            raise OutputExistsError(f'{str(path)!r} exists; pass --force to overwrite it')
        import shutil
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def write_messages(path: str | Path, messages: Iterable[Message], *,
                   storage: str = 'mcap', force: bool = False) -> Path:
    """
    Write ``messages`` to a new rosbag2 bag at ``path`` (a directory) and return it.

    ``storage`` is ``'mcap'`` or ``'sqlite3'``.  Connections are made per topic on first use.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    path = Path(path)
    _refuse_existing(path, force)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    store = typestore()
    connections: dict[str, Any] = {}
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, msgtype, log_ns, msg in messages:
            con = connections.get(topic)
            if con is None:
                con = writer.add_connection(topic, msgtype, typestore=store)
                connections[topic] = con
            writer.write(con, int(log_ns), store.serialize_cdr(msg, msgtype))
    return path


def sim_run_messages(result: SimResult, dt_s: float, t0_ns: int = 1_000_000_000,
                     encoder_pose: np.ndarray | None = None) -> Iterator[Message]:
    """
    Yield the recorded topics of a core simulation, tick by tick.

    Per control tick ``k`` (stamp ``t0 + k dt``): ``reference``, ``odom`` (encoder pose when
    given, encoder velocity), ``ground_truth`` (true C pose, the controller's ``pose`` input:
    the step runs on it, with the inputs of the same tick), then the controller's
    ``accel_cmd``, ``controller/velocity_target``, ``controller/tracking_error`` and
    ``controller/adaptation`` (theta_v1, theta_v2, theta_w1, theta_w2, v_b_hat, omega_b_hat).
    Log times increase by 1 us within a tick so the recorded order is the causal one.
    """
    f = MessageFactory()
    rows = result.series
    c = COLUMN
    step_ns = int(round(dt_s * 1e9))
    for k, row in enumerate(rows):
        stamp = t0_ns + k * step_ns
        ex, ey, eth = (encoder_pose[k] if encoder_pose is not None
                       else (row[c['x_c']], row[c['y_c']], row[c['theta']]))
        out = (
            ('/reference', ODOMETRY, f.odometry(stamp, row[c['ref_x']], row[c['ref_y']],
                                                row[c['ref_theta']], row[c['ref_v']],
                                                row[c['ref_omega']])),
            ('/odom', ODOMETRY, f.odometry(stamp, ex, ey, eth, row[c['v_enc']],
                                           row[c['omega_enc']])),
            ('/ground_truth', ODOMETRY, f.odometry(stamp, row[c['x_c']], row[c['y_c']],
                                                   row[c['theta']], row[c['v_enc']],
                                                   row[c['omega_enc']])),
            ('/accel_cmd', ACCEL_STAMPED, f.accel(stamp, row[c['v_dot']],
                                                  row[c['omega_dot']])),
            ('/controller/velocity_target', TWIST_STAMPED,
             f.twist(stamp, row[c['v_target']], row[c['omega_target']])),
            ('/controller/tracking_error', VECTOR3_STAMPED,
             f.vector(stamp, row[c['x_e']], row[c['y_e']], row[c['theta_e']])),
            ('/controller/adaptation', FLOAT64_ARRAY,
             f.float_array(row[[c['theta_v1'], c['theta_v2'], c['theta_w1'], c['theta_w2'],
                                c['v_b_hat'], c['omega_b_hat']]])),
        )
        for i, (topic, msgtype, msg) in enumerate(out):
            yield topic, msgtype, stamp + 1000 * i, msg


def make_humble_format(path: str | Path) -> Path:
    """
    Rewrite a sqlite3 bag written by :func:`write_messages` the way ROS 2 Humble writes it.

    Metadata version 5 (no ``type_description_hash``, ``custom_data``, ``ros_distro``), sqlite
    schema 3 (no message definitions table, no hash column).  Only for bags this module wrote.
    """
    path = Path(path)
    meta_path = path / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
    info = meta['rosbag2_bagfile_information']
    if info['storage_identifier'] != 'sqlite3':
        raise ValueError('only sqlite3 bags have a Humble layout here')
    info['version'] = 5
    for key in ('custom_data', 'ros_distro'):
        info.pop(key, None)
    for topic in info['topics_with_message_count']:
        topic['topic_metadata'].pop('type_description_hash', None)
    meta_path.write_text(yaml.safe_dump(meta, sort_keys=False), encoding='utf-8')
    for db in path.glob('*.db3'):
        with sqlite3.connect(db) as con:
            con.execute('ALTER TABLE topics DROP COLUMN type_description_hash')
            con.execute('DROP TABLE message_definitions')
            con.execute('DROP TABLE metadata')
            con.execute('UPDATE schema SET schema_version = 3')
        con.close()
    return path


def lifted_wheels_messages(dt_s: float, duration_s: float, k_v: float, k_w: float,
                           tau_s: float, v_b_mps: float, omega_b_radps: float,
                           noise: float = 0.0, seed: int = 0, t0_ns: int = 1_000_000_000
                           ) -> Iterator[Message]:
    """
    Yield a wheels-lifted calibration run: ``accel_cmd`` steps and the encoder ``odom``.

    The drives integrate the command into a setpoint and the free wheels follow
    ``k v_set + v_b`` through a first-order lag ``tau_s`` (the encoders see the bias when the
    wheels are lifted), plus white encoder noise of standard deviation ``noise`` [m/s, rad/s].
    The command is a staircase of accelerations: up, hold, down, reverse, for both axes.
    """
    f = MessageFactory()
    rng = np.random.default_rng(seed)
    steps = int(round(duration_s / dt_s))
    alpha = math.exp(-dt_s / tau_s) if tau_s > 0.0 else 0.0
    step_ns = int(round(dt_s * 1e9))
    v_set = w_set = 0.0
    v = w = 0.0
    pattern = (0.3, 0.0, -0.3, 0.0, -0.2, 0.0, 0.2, 0.0)
    for k in range(steps):
        stamp = t0_ns + k * step_ns
        phase = pattern[(k * len(pattern)) // max(steps, 1) % len(pattern)]
        u_v = phase
        u_w = 2.0 * phase * (1.0 if (k // 7) % 2 else -0.5)
        v_meas = v + noise * float(rng.standard_normal())
        w_meas = w + noise * float(rng.standard_normal())
        yield '/odom', ODOMETRY, stamp, f.odometry(stamp, 0.0, 0.0, 0.0, v_meas, w_meas)
        yield '/accel_cmd', ACCEL_STAMPED, stamp + 1000, f.accel(stamp, u_v, u_w)
        v_set += u_v * dt_s
        w_set += u_w * dt_s
        v = alpha * v + (1.0 - alpha) * (k_v * v_set + v_b_mps)
        w = alpha * w + (1.0 - alpha) * (k_w * w_set + omega_b_radps)
