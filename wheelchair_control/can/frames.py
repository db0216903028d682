"""
The bridge's TF (REP 105): the ``odom -> base_link`` transform of the encoder odometry.

No ROS in here: :func:`odom_to_base` gives the transform's content; the node layer
(``nodes/can_msgs_util.py``) turns it into a ``geometry_msgs/TransformStamped`` on ``/tf``,
where ``tf2_msgs`` is importable.  As in ros2_controllers' ``diff_drive_controller``: the parent
is the odometry's frame (``frames.odom``, REP 105's ``odom``: continuous, drifts), the child the
chair's body frame (``frames.base``, ``base_link``), at the axle mid-point C on the ground,
x forward, z up; the planar pose only (z, roll and pitch 0).  Switch it off (``tf.publish``)
where another node (an EKF such as robot_localization) owns ``odom -> base_link``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from wheelchair_control.can.odometry import OdometryState


@dataclass(frozen=True)
class PlanarTransform:
    """
    A transform of the ground plane, as TF carries it.

    Attributes
    ----------
    stamp_s:
        When it holds, on the node clock [s].
    parent_frame, child_frame:
        ``header.frame_id`` and ``child_frame_id``.
    x_m, y_m:
        Translation of the child's origin in the parent frame [m] (z is 0).
    quaternion_xyzw:
        Rotation of the child in the parent frame, a unit quaternion about z.

    """

    stamp_s: float
    parent_frame: str
    child_frame: str
    x_m: float
    y_m: float
    quaternion_xyzw: tuple[float, float, float, float]

    @property
    def yaw_rad(self) -> float:
        """Return the rotation about z [rad], in (-pi, pi]."""
        _, _, qz, qw = self.quaternion_xyzw
        return 2.0 * math.atan2(qz, qw) if qw >= 0.0 else 2.0 * math.atan2(-qz, -qw)


def odom_to_base(state: OdometryState, stamp_s: float, odom_frame: str,
                 base_frame: str) -> PlanarTransform:
    """Return the ``odom_frame -> base_frame`` transform of an odometry state at ``stamp_s``."""
    half = 0.5 * state.theta_rad
    return PlanarTransform(stamp_s, odom_frame, base_frame, state.x_m, state.y_m,
                           (0.0, 0.0, math.sin(half), math.cos(half)))


__all__ = ['odom_to_base', 'PlanarTransform']
