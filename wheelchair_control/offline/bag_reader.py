"""
Read the topics of a recorded run from a rosbag2 bag into numpy arrays, ROS-free.

Bags are rosbag2 directories in MCAP or sqlite3 storage (Jazzy, and Humble's older metadata
format), read with rosbags' ``AnyReader`` and the Jazzy typestore (Humble bags carry no
message definitions; their standard types are the same).  Each *role* of the replay (the
controller's ``pose`` input, ``odom``, ``reference``, the recorded ``accel_cmd`` ...) maps to a
topic; a role's messages become a :class:`TopicSeries` of header stamps and the few fields the
tools use, in SI units.

Two decoders give the same numbers: the fast path reads only the needed float64 fields from
the raw CDR bytes (:mod:`~wheelchair_control.offline.cdr_fields`); the reference path
deserialises every message with rosbags.  Every problem with the bag (missing, truncated,
empty, a missing topic, a wrong message type, stamps that jump back) raises :class:`BagError`
with one line that names it.  Bags are only ever opened read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from wheelchair_control.core.geometry import QUATERNION_NORM_TOLERANCE
from wheelchair_control.offline import cdr_fields
from wheelchair_control.offline.errors import BagError

ODOMETRY = 'nav_msgs/msg/Odometry'
ACCEL_STAMPED = 'geometry_msgs/msg/AccelStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
POSE_COV_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
CLOCK = 'rosgraph_msgs/msg/Clock'

#: Message types accepted for each role.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    'pose': (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED),
    'odom': (ODOMETRY,),
    'reference': (ODOMETRY,),
    'accel_cmd': (ACCEL_STAMPED,),
    'velocity_target': (TWIST_STAMPED,),
    'tracking_error': (VECTOR3_STAMPED,),
    'adaptation': (FLOAT64_ARRAY,),
    'clock': (CLOCK,),
}

#: Topic names tried for each role, in order (relative: a leading '/' is ignored).  In
#: simulation the controller's ``pose`` input is the platform's ``ground_truth``.
DEFAULT_TOPICS: dict[str, tuple[str, ...]] = {
    'pose': ('pose', 'ground_truth'),
    'odom': ('odom',),
    'reference': ('reference',),
    'accel_cmd': ('accel_cmd',),
    'velocity_target': ('controller/velocity_target',),
    'tracking_error': ('controller/tracking_error',),
    'adaptation': ('controller/adaptation',),
    'clock': ('clock',),
}

#: The roles an open-loop replay needs.
CONTROLLER_INPUTS = ('pose', 'odom', 'reference')

ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class TopicSeries:
    """
    The decoded messages of one topic.

    Attributes
    ----------
    topic, msgtype:
        Topic name as recorded, ROS 2 message type.
    order:
        Position of each message in the bag's recorded order (shared across topics), int64.
    log_ns:
        Time the recorder received each message [ns], int64.
    stamp_ns:
        Header stamp of each message [ns], int64.
    fields:
        Field name -> float64 array, one value per message (``data`` of a multi-array is 2-D,
        padded with NaN).  Poses give ``x, y`` [m], ``theta`` [rad, wrapped]; odometry also
        ``v`` [m/s], ``omega`` [rad/s]; ``accel_cmd`` gives ``v_dot``, ``omega_dot``.

    """

    topic: str
    msgtype: str
    order: np.ndarray
    log_ns: np.ndarray
    stamp_ns: np.ndarray
    fields: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.order)

    @property
    def stamp_s(self) -> np.ndarray:
        """Header stamps [s] as float64."""
        return self.stamp_ns * 1e-9

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]


@dataclass(frozen=True)
class BagInfo:
    """What is in a bag: storage, message count, and topic name -> (type, message count)."""

    path: Path
    storage: str
    message_count: int
    topics: dict[str, tuple[str, int]]
    start_ns: int
    end_ns: int

    def describe_topics(self) -> str:
        """Return the topics as one line: ``/a (pkg/msg/T, 10), /b (...)``."""
        if not self.topics:
            return 'no topics'
        return ', '.join(f'{name} ({kind}, {count})'
                         for name, (kind, count) in sorted(self.topics.items()))


@dataclass(frozen=True)
class BagData:
    """The series of the requested roles, and what else the bag holds."""

    info: BagInfo
    series: dict[str, TopicSeries] = field(default_factory=dict)

    def has(self, role: str) -> bool:
        """Return True if ``role`` was found and read."""
        return role in self.series

    def __getitem__(self, role: str) -> TopicSeries:
        return self.series[role]


def yaw_from_quaternion(qx: Any, qy: Any, qz: Any, qw: Any) -> Any:
    """
    Return the heading [rad] in [-pi, pi] of a quaternion (REP 103 yaw), numpy-friendly.

    NaN where the quaternion is no rotation (norm further than
    :data:`~wheelchair_control.core.geometry.QUATERNION_NORM_TOLERANCE` from 1, e.g. all
    zero), as the nodes read it.
    """
    norm = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return np.where(np.abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE, yaw, np.nan)


def parse_topic_overrides(text: str | None) -> dict[str, str]:
    """
    Parse ``pose=/a,odom=/b`` into ``{'pose': '/a', 'odom': '/b'}``.

    Raises :class:`BagError` for an unknown role or a malformed item.
    """
    out: dict[str, str] = {}
    if not text:
        return out
    for item in text.split(','):
        role, sep, topic = item.partition('=')
        role, topic = role.strip(), topic.strip()
        if not sep or not role or not topic:
            raise BagError(f'--topics item {item!r} is not ROLE=TOPIC')
        if role not in ROLE_TYPES:
            raise BagError(f'--topics: unknown role {role!r}; roles are '
                           f'{", ".join(ROLE_TYPES)}')
        out[role] = topic
    return out


def resolve_bag_path(path: str | Path) -> Path:
    """Return the rosbag2 directory of ``path`` (a directory, or a file inside one)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {str(path)!r}')
    if path.is_file():
        if (path.parent / 'metadata.yaml').is_file():
            return path.parent
        raise BagError(f'{str(path)!r} is not in a rosbag2 directory (no metadata.yaml '
                       'beside it)')
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{str(path)!r} is not a rosbag2 bag (no metadata.yaml)')
    return path


def _typestore() -> Any:
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader
    reader = AnyReader([path], default_typestore=_typestore())
    try:
        reader.open()
    except Exception as err:  # rosbags raises many kinds on damaged files
        raise BagError(f'cannot read bag {str(path)!r}: {_one_line(err)}') from err
    return reader


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return (text[0] if text else type(err).__name__)[:200]


def _info(reader: Any, path: Path) -> BagInfo:
    counts: dict[str, int] = {}
    kinds: dict[str, str] = {}
    for con in reader.connections:
        counts[con.topic] = counts.get(con.topic, 0) + con.msgcount
        kinds[con.topic] = con.msgtype
    storage = _storage_of(path)
    return BagInfo(path, storage, sum(counts.values()),
                   {t: (kinds[t], counts[t]) for t in counts},
                   int(reader.start_time) if counts else 0,
                   int(reader.end_time) if counts else 0)


def _storage_of(path: Path) -> str:
    if any(path.glob('*.mcap')):
        return 'mcap'
    if any(path.glob('*.db3')):
        return 'sqlite3'
    return 'unknown'


def bag_info(path: str | Path) -> BagInfo:
    """Return what a bag holds, without reading its messages."""
    directory = resolve_bag_path(path)
    reader = _open_reader(directory)
    try:
        return _info(reader, directory)
    finally:
        reader.close()


def _normalise(topic: str) -> str:
    return topic.strip().lstrip('/')


def _find_topic(info: BagInfo, role: str, override: str | None) -> str | None:
    """Return the bag's topic for ``role`` or None; a name matches with or without '/'."""
    by_name = {_normalise(t): t for t in info.topics}
    candidates = (override,) if override else DEFAULT_TOPICS[role]
    for name in candidates:
        key = _normalise(name)
        if key in by_name:
            return by_name[key]
    if not override:
        # a namespaced recording: /chair/odom for odom
        for name in candidates:
            ends = [t for k, t in by_name.items() if k.endswith('/' + _normalise(name))]
            if len(ends) == 1:
                return ends[0]
    return None


def select_topics(info: BagInfo, required: Iterable[str], optional: Iterable[str] = (),
                  overrides: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Map roles to the bag's topics and check the message types.

    Raises :class:`BagError` naming the missing topics and listing what the bag has, or the
    topic of the wrong type.
    """
    overrides = dict(overrides or {})
    out: dict[str, str] = {}
    missing = []
    for role in required:
        topic = _find_topic(info, role, overrides.get(role))
        if topic is None:
            wanted = overrides.get(role) or ' or '.join(DEFAULT_TOPICS[role])
            missing.append(f'{role} ({wanted})')
        else:
            out[role] = topic
    if missing:
        raise BagError(f'bag {str(info.path)!r} has no topic for {", ".join(missing)}; '
                       f'it has: {info.describe_topics()}')
    for role in optional:
        topic = _find_topic(info, role, overrides.get(role))
        if topic is not None:
            out[role] = topic
    for role, topic in out.items():
        kind = info.topics[topic][0]
        if kind not in ROLE_TYPES[role]:
            raise BagError(f'topic {topic!r} is {kind}, but {role} needs '
                           f'{" or ".join(ROLE_TYPES[role])}')
    return out


class _Collected:
    """Raw messages of one topic as read, before decoding."""

    __slots__ = ('order', 'log_ns', 'raw', 'msgtype')

    def __init__(self, msgtype: str) -> None:
        self.msgtype = msgtype
        self.order: list[int] = []
        self.log_ns: list[int] = []
        self.raw: list[bytes] = []


def _collect(reader: Any, path: Path, topics: Mapping[str, str], total: int,
             progress: ProgressFn | None) -> dict[str, _Collected]:
    by_topic: dict[str, _Collected] = {}
    connections = []
    for con in reader.connections:
        if con.topic in topics.values():
            connections.append(con)
            by_topic.setdefault(con.topic, _Collected(con.msgtype))
    every = max(1, total // 100)
    index = 0
    try:
        for con, log_ns, raw in reader.messages(connections=connections):
            bucket = by_topic[con.topic]
            bucket.order.append(index)
            bucket.log_ns.append(log_ns)
            bucket.raw.append(raw)
            index += 1
            if progress is not None and index % every == 0:
                progress(index, total)
    except Exception as err:  # truncated chunks, bad CRCs, sqlite errors ...
        raise BagError(f'cannot read bag {str(path)!r} past message {index}: '
                       f'{_one_line(err)}') from err
    if progress is not None:
        progress(total, total)
    for con in connections:
        expected = sum(c.msgcount for c in connections if c.topic == con.topic)
        got = len(by_topic[con.topic].raw)
        if got != expected:
            raise BagError(f'bag {str(path)!r} is truncated or corrupted: read {got} of the '
                           f'{expected} messages its index lists on {con.topic!r}')
    return by_topic


def _fields_from_message(msg: Any, msgtype: str) -> dict[str, Any]:
    """Return the fields of a deserialised message (the reference decoder; TopicSeries)."""
    if msgtype in (ODOMETRY, POSE_COV_STAMPED):
        pose = msg.pose.pose
    elif msgtype == POSE_STAMPED:
        pose = msg.pose
    else:
        pose = None
    out: dict[str, Any] = {}
    if pose is not None:
        q = pose.orientation
        out.update(x=pose.position.x, y=pose.position.y, qx=q.x, qy=q.y, qz=q.z, qw=q.w)
    if msgtype == ODOMETRY:
        out.update(v=msg.twist.twist.linear.x, omega=msg.twist.twist.angular.z)
    elif msgtype == ACCEL_STAMPED:
        out.update(v_dot=msg.accel.linear.x, omega_dot=msg.accel.angular.z)
    elif msgtype == TWIST_STAMPED:
        out.update(v=msg.twist.linear.x, omega=msg.twist.angular.z)
    elif msgtype == VECTOR3_STAMPED:
        out.update(x=msg.vector.x, y=msg.vector.y, z=msg.vector.z)
    elif msgtype == FLOAT64_ARRAY:
        out.update(data=np.asarray(msg.data, dtype=float))
    return out


def _stamp_of(msg: Any, msgtype: str) -> int:
    if msgtype == FLOAT64_ARRAY:
        return -1
    stamp = msg.clock if msgtype == CLOCK else msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _decode_slow(bucket: _Collected, topic: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    store = _typestore()
    stamps = np.empty(len(bucket.raw), dtype=np.int64)
    columns: dict[str, list[Any]] = {}
    for i, raw in enumerate(bucket.raw):
        try:
            msg = store.deserialize_cdr(raw, bucket.msgtype)
        except Exception as err:
            raise BagError(f'message {i} on {topic!r} is not a valid {bucket.msgtype}: '
                           f'{_one_line(err)}') from err
        stamps[i] = _stamp_of(msg, bucket.msgtype)
        for name, value in _fields_from_message(msg, bucket.msgtype).items():
            columns.setdefault(name, []).append(value)
    fields: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        if name == 'data':
            width = max((len(v) for v in values), default=0)
            table = np.full((len(values), width), math.nan)
            for i, v in enumerate(values):
                table[i, :len(v)] = v
            fields[name] = table
        else:
            fields[name] = np.asarray(values, dtype=float)
    return stamps, fields


def _decode_fast(bucket: _Collected, topic: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    layout = cdr_fields.LAYOUTS.get(bucket.msgtype)
    if layout is None:
        return _decode_slow(bucket, topic)
    try:
        return cdr_fields.decode(bucket.raw, layout)
    except cdr_fields.CdrEncodingError:
        return _decode_slow(bucket, topic)  # big-endian or parameter-list CDR: rosbags reads it
    except cdr_fields.CdrLayoutError as err:
        raise BagError(f'a message on {topic!r} is not a valid {bucket.msgtype}: {err}') \
            from err


def _finish_fields(fields: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if 'qw' in fields:
        fields['theta'] = yaw_from_quaternion(fields['qx'], fields['qy'], fields['qz'],
                                              fields['qw'])
    return fields


def check_stamps(series: TopicSeries) -> None:
    """Raise :class:`BagError` if header stamps go back in time or are not finite."""
    if series.msgtype == FLOAT64_ARRAY or len(series) < 2:
        return
    steps = np.diff(series.stamp_ns)
    back = np.nonzero(steps < 0)[0]
    if len(back):
        i = int(back[0]) + 1
        raise BagError(f'stamps on {series.topic!r} go back in time at message {i}: '
                       f'{series.stamp_ns[i - 1] * 1e-9:.9f} s then '
                       f'{series.stamp_ns[i] * 1e-9:.9f} s (pass --allow-stamp-jumps to '
                       'replay it as recorded)')


def _check_finite(series: TopicSeries) -> None:
    for name, values in series.fields.items():
        if name == 'data':
            continue
        bad = np.nonzero(~np.isfinite(values))[0]
        if len(bad) and name == 'theta' and 'qw' in series.fields:
            i = int(bad[0])
            f = series.fields
            norm = math.sqrt(sum(float(f[k][i]) ** 2 for k in ('qx', 'qy', 'qz', 'qw')))
            raise BagError(f'the orientation of message {i} on {series.topic!r} is no rotation '
                           f'(quaternion norm {norm:.3g})')
        if len(bad):
            raise BagError(f'field {name!r} of message {int(bad[0])} on {series.topic!r} is '
                           f'{float(values[bad[0]])!r}')


def read_bag(path: str | Path, required: Sequence[str], optional: Sequence[str] = (),
             overrides: Mapping[str, str] | None = None, *, fast: bool = True,
             check_order: bool = True, allow_nonfinite: bool = False,
             progress: ProgressFn | None = None) -> BagData:
    """
    Read the topics of ``required`` and (when present) ``optional`` roles.

    Parameters
    ----------
    path:
        A rosbag2 directory, or a file inside one.
    required, optional:
        Roles (keys of :data:`ROLE_TYPES`).
    overrides:
        Role -> topic name, in place of :data:`DEFAULT_TOPICS`.
    fast:
        Decode only the needed fields from the raw bytes (same numbers, several times faster).
    check_order:
        Refuse a bag whose header stamps go back in time on a topic.
    allow_nonfinite:
        Keep NaN/inf values (the controller's own input checks then see them).
    progress:
        Called as ``progress(messages_read, messages_total)`` while reading.

    """
    directory = resolve_bag_path(path)
    reader = _open_reader(directory)
    try:
        info = _info(reader, directory)
        if info.message_count == 0:
            raise BagError(f'bag {str(directory)!r} holds no messages')
        topics = select_topics(info, required, optional, overrides)
        total = sum(info.topics[t][1] for t in set(topics.values()))
        collected = _collect(reader, directory, topics, total, progress)
    finally:
        reader.close()
    series: dict[str, TopicSeries] = {}
    decode = _decode_fast if fast else _decode_slow
    for role, topic in topics.items():
        bucket = collected.get(topic) or _Collected(info.topics[topic][0])
        if not bucket.raw and role in required:
            raise BagError(f'topic {topic!r} ({role}) has no messages in '
                           f'{str(directory)!r}')
        stamps, fields = decode(bucket, topic)
        item = TopicSeries(topic, bucket.msgtype, np.asarray(bucket.order, dtype=np.int64),
                           np.asarray(bucket.log_ns, dtype=np.int64), stamps,
                           _finish_fields(fields))
        if check_order:
            check_stamps(item)
        if not allow_nonfinite:
            _check_finite(item)
        series[role] = item
    return BagData(info, series)
