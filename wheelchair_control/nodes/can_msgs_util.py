"""
Message and parameter helpers of the ``can_bridge`` node (the node layer: imports ROS).

Stamps, quaternions and parameter descriptors come from the node layer's shared
``conversions`` and ``ros_params``; what is here is the bridge's own.
"""

from __future__ import annotations

import importlib
import time
from typing import Any, Iterable, Mapping, Sequence

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Quaternion, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from wheelchair_control.can.bridge_core import BITS_PER_FRAME
from wheelchair_control.can.frames import PlanarTransform
from wheelchair_control.can.odometry import OdometryState
from wheelchair_control.core.params import NodeSpec
from wheelchair_control.nodes.conversions import yaw_to_quaternion
from wheelchair_control.nodes.ros_params import descriptor

#: Variance written for the unobserved odometry axes (z, roll, pitch) [m^2, rad^2].
UNOBSERVED_VARIANCE = 1e6


def declare_from_spec(node: Node, spec: NodeSpec) -> None:
    """Declare every parameter of ``spec`` on ``node``, with its default and descriptor."""
    node.declare_parameters('', [(p.name, p.default, descriptor(p)) for p in spec.params])


def parameter_values(node: Node, spec: NodeSpec) -> dict[str, Any]:
    """Return the current values of the parameters of ``spec`` by dotted name."""
    return {p.name: node.get_parameter(p.name).value for p in spec.params}


def odometry_msg(state: OdometryState, stamp: TimeMsg, odom_frame: str,
                 base_frame: str) -> Odometry:
    """
    Return the odometry message of an encoder odometry state.

    The 6x6 covariances (x, y, z, roll, pitch, yaw) take the planar 3x3 / 2x2 blocks; the
    unobserved axes get :data:`UNOBSERVED_VARIANCE`.
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = odom_frame
    msg.child_frame_id = base_frame
    msg.pose.pose.position.x = state.x_m
    msg.pose.pose.position.y = state.y_m
    msg.pose.pose.orientation = yaw_to_quaternion(state.theta_rad)
    msg.twist.twist.linear.x = state.v_m_s
    msg.twist.twist.angular.z = state.omega_rad_s
    pose = [0.0] * 36
    twist = [0.0] * 36
    planar = (0, 1, 5)
    for i, row in enumerate(planar):
        for j, col in enumerate(planar):
            pose[6 * row + col] = float(state.pose_covariance[i, j])
    for k in (2, 3, 4):
        pose[7 * k] = UNOBSERVED_VARIANCE
    twist_axes = (0, 5)
    for i, row in enumerate(twist_axes):
        for j, col in enumerate(twist_axes):
            twist[6 * row + col] = float(state.twist_covariance[i, j])
    for k in (1, 2, 3, 4):
        twist[7 * k] = UNOBSERVED_VARIANCE
    msg.pose.covariance = pose
    msg.twist.covariance = twist
    return msg


def tf_message_type() -> tuple[Any, str]:
    """
    Return ``(tf2_msgs.msg.TFMessage, '')``, or ``(None, why)`` where it is not importable.

    ``tf2_msgs`` is not on PyPI: a pip-only install has no /tf; a ROS install has.
    """
    try:
        module = importlib.import_module('tf2_msgs.msg')
    except ImportError as err:
        return None, f'tf2_msgs is not importable ({err})'
    return module.TFMessage, ''


def transform_msg(transform: PlanarTransform, stamp: TimeMsg) -> TransformStamped:
    """Return the ``TransformStamped`` of a planar transform (z, roll, pitch 0)."""
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = transform.parent_frame
    msg.child_frame_id = transform.child_frame
    msg.transform.translation.x = float(transform.x_m)
    msg.transform.translation.y = float(transform.y_m)
    qx, qy, qz, qw = transform.quaternion_xyzw
    msg.transform.rotation = Quaternion(x=qx, y=qy, z=qz, w=qw)
    return msg


def joint_state_msg(stamp: TimeMsg, names: Sequence[str], positions_rad: Sequence[float],
                    velocities_rad_s: Sequence[float],
                    efforts_nm: Sequence[float]) -> JointState:
    """Return a joint state of the wheels [rad, rad/s, N m]."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(p) for p in positions_rad]
    msg.velocity = [float(v) for v in velocities_rad_s]
    msg.effort = [float(e) for e in efforts_nm]
    return msg


LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, Any] | Iterable[tuple[str, Any]]) -> DiagnosticStatus:
    """Return a diagnostic status; ``level`` is OK, WARN, ERROR or STALE."""
    items = values.items() if isinstance(values, Mapping) else values
    return DiagnosticStatus(level=LEVELS[level], name=name, hardware_id=hardware_id,
                            message=message,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in items])


class BusLoad:
    """The bus load between two diagnostics, from frame counts (``now_s`` monotonic [s])."""

    def __init__(self, now_s: float) -> None:
        self._frames, self._then_s = 0, now_s

    def update(self, frames: int, now_s: float, bitrate: int) -> float:
        """Return the fraction of the bit rate used since the last call."""
        load = ((frames - self._frames) * BITS_PER_FRAME / max(now_s - self._then_s, 1e-3)
                / bitrate)
        self._frames, self._then_s = frames, now_s
        return load


def drive_diagnostic_status(drive: Any, heartbeat_timeout_s: float,
                            bridge_level: str) -> DiagnosticStatus:
    """
    Return the status of one drive (a :class:`~wheelchair_control.can.drive.Cia402Drive`).

    ERROR in Fault or with its heartbeat older than ``heartbeat_timeout_s`` [s]; WARN while the
    bridge is in ERROR; else OK.
    """
    feedback, emcy = drive.feedback, drive.last_emcy
    lost = drive.heartbeat_age_s() > heartbeat_timeout_s
    level = ('ERROR' if drive.state.value == 'fault' or lost
             else 'WARN' if bridge_level == 'ERROR' else 'OK')
    return diagnostic_status(
        f'can_bridge: {drive.config.name} drive', f'CANopen node {drive.config.node_id}', level,
        drive.state.value, {
            'nmt_state': drive.nmt_state, 'cia402_state': drive.state.value,
            'target_state': drive.target_state.value, 'mode': drive.config.mode.name,
            'mode_display': feedback.mode_display if feedback else 'none',
            'last_emcy': str(emcy) if emcy else 'none',
            'heartbeat_age_s': f'{drive.heartbeat_age_s():.3f}',
            'position_inc': feedback.position_inc if feedback else 'none',
            'velocity_inc_s': feedback.velocity_inc_s if feedback else 'none'})


def bridge_diagnostics(stamp: TimeMsg, core: Any, master: Any, drives: Sequence[Any],
                       bus_load: BusLoad, config_error: str,
                       extra: Mapping[str, Any]) -> DiagnosticArray:
    """
    Return the bridge's ``/diagnostics``.

    The status of its :class:`~wheelchair_control.can.bridge_core.BridgeCore` with the bus
    figures and ``extra``, then one status per drive.
    """
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    if core is None:
        msg.status = [diagnostic_status('can_bridge: bridge', 'can_bridge',
                                        'ERROR' if config_error else 'OK',
                                        config_error or 'unconfigured', {})]
        return msg
    status, config = core.status(), core.config
    values: dict[str, Any] = {**status.values, **extra}
    if master is not None:
        frames = master.frames_sent + core.counters['rpdos_sent'] + master.frames_received
        load = bus_load.update(frames, time.monotonic(), config.bitrate)
        values.update({'bus': f'{config.interface}/{config.channel}',
                       'bus_load': f'{100.0 * load:.1f} %',
                       'error_frames': master.error_frames, 'bus_off': master.bus_off,
                       'heartbeat_running': master.heartbeat_running})
    msg.status = [diagnostic_status('can_bridge: bridge', 'can_bridge', status.level,
                                    status.message, values),
                  *(drive_diagnostic_status(d, config.drive_heartbeat_timeout_s, status.level)
                    for d in drives)]
    return msg
