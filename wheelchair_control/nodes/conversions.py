"""
Messages <-> the plain numbers and dataclasses of the algorithm layer: the only place that does it.

Stamps travel as ``float`` seconds in the algorithm layer (:func:`stamp_to_s`) and back as
integer nanoseconds rounded from them (:func:`s_to_stamp`); below about 1e6 s (simulated time)
the round trip is exact to the nanosecond.  Headings are yaw angles [rad] about +z (REP 103);
quaternions carry no roll or pitch.
"""

from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import (AccelStamped, PoseStamped, Quaternion, TwistStamped,
                               Vector3Stamped)
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wheelchair_control.core.control_loop import Status
from wheelchair_control.core.controller import Command, Diagnostics
from wheelchair_control.core.geometry import g_from_c, Pose, QUATERNION_NORM_TOLERANCE
from wheelchair_control.core.paper_platform import WheelState
from wheelchair_control.core.path_reference import PathPose
from wheelchair_control.core.trajectories import Reference

#: Labels of ``~/adaptation`` (``Float64MultiArray``), in order.
ADAPTATION_LABELS = ('theta_v1', 'theta_v2', 'theta_w1', 'theta_w2', 'v_model', 'omega_model',
                     'v_b_hat', 'omega_b_hat')


_LEVELS = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}


# -- time

def stamp_to_s(stamp: TimeMsg) -> float:
    """Return a ``builtin_interfaces/Time`` as seconds [s]."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp: TimeMsg) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds (exact)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(nanoseconds: int) -> TimeMsg:
    """Return integer nanoseconds as a ``builtin_interfaces/Time``."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return TimeMsg(sec=sec, nanosec=nanosec)


def s_to_stamp(seconds: float) -> TimeMsg:
    """Return seconds [s] as a ``builtin_interfaces/Time``, rounded to the nanosecond."""
    return ns_to_stamp(round(seconds * 1e9))


# -- angles

def yaw_to_quaternion(yaw_rad: float) -> Quaternion:
    """Return the rotation by ``yaw_rad`` about +z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw_rad), w=math.cos(0.5 * yaw_rad))


def quaternion_to_yaw(q: Quaternion) -> float:
    """
    Return the yaw [rad, in (-pi, pi]] of a quaternion (roll and pitch ignored).

    NaN when ``q`` is not a rotation: a component NaN/inf, or a norm further than
    :data:`QUATERNION_NORM_TOLERANCE` from 1 (an all-zero quaternion, never set, is not
    heading 0), so that the input gate drops the message as ``nonfinite``.
    """
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:  # NaN fails it too
        return math.nan
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


# -- reference, pose, odometry

def reference_to_odometry(ref: Reference, stamp: TimeMsg, frame_id: str,
                          child_frame_id: str = 'reference') -> Odometry:
    """Return the ``reference`` message: pose = reference G pose, twist = (v_R, omega_R)."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(ref.x)
    msg.pose.pose.position.y = float(ref.y)
    msg.pose.pose.orientation = yaw_to_quaternion(ref.theta)
    msg.twist.twist.linear.x = float(ref.v)
    msg.twist.twist.angular.z = float(ref.omega)
    return msg


def reference_to_pose(ref: Reference, stamp: TimeMsg, frame_id: str) -> PoseStamped:
    """Return the reference G pose as a ``PoseStamped`` (a pose of ``reference_path``)."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.position.x = float(ref.x)
    msg.pose.position.y = float(ref.y)
    msg.pose.orientation = yaw_to_quaternion(ref.theta)
    return msg


def odometry_to_reference_args(msg: Odometry) -> tuple[float, float, float, float, float, float]:
    """Return ``(stamp_s, x, y, theta, v, omega)`` of a ``reference`` message."""
    pose = msg.pose.pose
    twist = msg.twist.twist
    return (stamp_to_s(msg.header.stamp), pose.position.x, pose.position.y,
            quaternion_to_yaw(pose.orientation), twist.linear.x, twist.angular.z)


def odometry_to_pose_args(msg: Odometry) -> tuple[float, float, float, float]:
    """Return ``(stamp_s, x, y, theta)`` of the pose of C in a ``pose`` message."""
    pose = msg.pose.pose
    return (stamp_to_s(msg.header.stamp), pose.position.x, pose.position.y,
            quaternion_to_yaw(pose.orientation))


def odometry_to_twist_args(msg: Odometry) -> tuple[float, float, float]:
    """Return ``(stamp_s, v, omega)`` of the encoder twist in an ``odom`` message."""
    twist = msg.twist.twist
    return stamp_to_s(msg.header.stamp), twist.linear.x, twist.angular.z


def platform_odometry(pose: Pose, v_mps: float, omega_radps: float, stamp: TimeMsg,
                      frame_id: str, child_frame_id: str,
                      pose_variance: Sequence[float] = (0.0, 0.0, 0.0),
                      twist_variance: Sequence[float] = (0.0, 0.0)) -> Odometry:
    """
    Return an ``Odometry`` of C: pose [m, m, rad], twist (v [m/s], omega [rad/s]) in C's frame.

    ``pose_variance``: x [m^2], y [m^2], yaw [rad^2]; ``twist_variance``: v [(m/s)^2],
    omega [(rad/s)^2], on the diagonals of the covariances (unused axes get 1e6: unknown).
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose.x)
    msg.pose.pose.position.y = float(pose.y)
    msg.pose.pose.orientation = yaw_to_quaternion(pose.theta)
    msg.twist.twist.linear.x = float(v_mps)
    msg.twist.twist.angular.z = float(omega_radps)
    unknown = 1e6
    pose_cov = [0.0] * 36
    twist_cov = [0.0] * 36
    for i, value in zip((0, 7, 35), pose_variance):
        pose_cov[i] = float(value)
    for i in (14, 21, 28):
        pose_cov[i] = unknown
        twist_cov[i] = unknown
    twist_cov[0], twist_cov[35] = (float(v) for v in twist_variance)
    twist_cov[7] = unknown
    msg.pose.covariance = pose_cov
    msg.twist.covariance = twist_cov
    return msg


def joint_state(wheels: WheelState, stamp: TimeMsg, names: Sequence[str]) -> JointState:
    """Return the wheel positions [rad] and velocities [rad/s], left then right."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(wheels.position_left), float(wheels.position_right)]
    msg.velocity = [float(wheels.velocity_left), float(wheels.velocity_right)]
    return msg


# -- controller outputs

def command_to_accel(command: Command, stamp: TimeMsg, frame_id: str) -> AccelStamped:
    """Return ``accel_cmd``: ``accel.linear.x`` = v_dot, ``accel.angular.z`` = omega_dot."""
    msg = AccelStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.accel.linear.x = float(command.v_dot)
    msg.accel.angular.z = float(command.omega_dot)
    return msg


def accel_to_command(msg: AccelStamped) -> tuple[float, Command]:
    """Return ``(stamp_s, Command)`` of an ``accel_cmd`` message."""
    return stamp_to_s(msg.header.stamp), Command(msg.accel.linear.x, msg.accel.angular.z)


def velocity_target(diag: Diagnostics, stamp: TimeMsg, frame_id: str) -> TwistStamped:
    """Return ``~/velocity_target``: (v_T [m/s], omega_T [rad/s])."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.twist.linear.x = float(diag.v_target)
    msg.twist.angular.z = float(diag.omega_target)
    return msg


def tracking_error(diag: Diagnostics, stamp: TimeMsg, frame_id: str) -> Vector3Stamped:
    """Return ``~/tracking_error``: (x_e [m], y_e [m], theta_e [rad]) in the platform frame."""
    msg = Vector3Stamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.vector.x = float(diag.error.x_e)
    msg.vector.y = float(diag.error.y_e)
    msg.vector.z = float(diag.error.theta_e)
    return msg


def adaptation(diag: Diagnostics) -> Float64MultiArray:
    """Return ``~/adaptation``: the values of :data:`ADAPTATION_LABELS`, one labelled dimension."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(ADAPTATION_LABELS),
                                          size=len(ADAPTATION_LABELS),
                                          stride=len(ADAPTATION_LABELS))]
    msg.data = [float(v) for v in (diag.theta_v[0], diag.theta_v[1], diag.theta_omega[0],
                                   diag.theta_omega[1], diag.v_model, diag.omega_model,
                                   diag.v_b_hat, diag.omega_b_hat)]
    return msg


def diagnostic_status(status: Status, name: str, hardware_id: str = '') -> DiagnosticStatus:
    """Return a ``DiagnosticStatus`` of a :class:`Status` of the algorithm layer."""
    return DiagnosticStatus(level=_LEVELS[int(status.level)], name=name, message=status.message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in status.values.items()])


def g_pose(pose: Pose, a_m: float) -> tuple[float, float, float]:
    """Return the pose of G (x [m], y [m], theta [rad]) from the pose of C."""
    x, y = g_from_c(pose.x, pose.y, pose.theta, a_m)
    return x, y, pose.theta


def path_to_poses(msg: Path) -> list[PathPose]:
    """
    Return the poses of C of a ``nav_msgs/Path`` (Nav2's ``plan``, RViz).

    A pose whose quaternion is all zeros (not a rotation) has no yaw.
    """
    poses = []
    for stamped in msg.poses:
        q = stamped.pose.orientation
        no_yaw = q.x == 0.0 and q.y == 0.0 and q.z == 0.0 and q.w == 0.0
        poses.append(PathPose(stamped.pose.position.x, stamped.pose.position.y,
                              None if no_yaw else quaternion_to_yaw(q)))
    return poses


def poses_to_path(poses: Sequence[PathPose], stamp: TimeMsg, frame_id: str) -> Path:
    """Return a ``nav_msgs/Path`` of poses of C (a missing yaw: the direction of the chord)."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for i, pose in enumerate(poses):
        yaw = pose.yaw
        if yaw is None:
            a, b = (poses[i], poses[i + 1]) if i + 1 < len(poses) else (poses[i - 1], poses[i])
            yaw = math.atan2(b.y - a.y, b.x - a.x)
        stamped = PoseStamped()
        stamped.header.stamp = stamp
        stamped.header.frame_id = frame_id
        stamped.pose.position.x = float(pose.x)
        stamped.pose.position.y = float(pose.y)
        stamped.pose.orientation = yaw_to_quaternion(yaw)
        msg.poses.append(stamped)
    return msg
