"""
Planar transforms from TF, where ``tf2_ros`` is importable (issue 17 item 3: Nav2's plans).

Nav2 plans in ``map``; the trajectory publisher's reference is in its ``frame_id`` (``odom`` on
the chair).  :func:`make_tf_lookup` returns a :class:`TfLookup` (a ``tf2_ros`` buffer and
listener on the node) or, where ``tf2_ros`` is not importable (PyPI's ROS has none), ``None``
and the reason, which the node logs once at start-up and repeats in each refusal of a plan in
another frame.  A lookup takes the latest transform (a plan is a route, not a stamped
measurement) and returns its planar part: x, y [m] and yaw [rad] (roll and pitch dropped).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
import rclpy.time

from wheelchair_control.nodes.conversions import quaternion_to_yaw


class TfError(RuntimeError):
    """No transform between two frames (TF's lookup failed: its reason is the message)."""


class TfLookup:
    """A ``tf2_ros`` buffer and listener on ``node``; :meth:`planar` looks a transform up."""

    def __init__(self, node: Node, tf2_ros: Any) -> None:
        self._tf2_ros = tf2_ros
        self.buffer = tf2_ros.Buffer()
        self.listener = tf2_ros.TransformListener(self.buffer, node)

    def planar(self, target_frame: str, source_frame: str) -> tuple[float, float, float]:
        """
        Return (x [m], y [m], yaw [rad]) taking ``source_frame`` coordinates into ``target_frame``.

        Raises :class:`TfError` with TF's reason when there is none (yet).
        """
        try:
            stamped = self.buffer.lookup_transform(target_frame.lstrip('/'),
                                                   source_frame.lstrip('/'), rclpy.time.Time())
        except self._tf2_ros.TransformException as err:
            raise TfError(f'no transform from {source_frame!r} to {target_frame!r}: '
                          f'{err}') from err
        t = stamped.transform
        return (float(t.translation.x), float(t.translation.y),
                quaternion_to_yaw(t.rotation))


def make_tf_lookup(node: Node) -> tuple[TfLookup | None, str]:
    """Return a :class:`TfLookup` on ``node`` and ``''``, or ``None`` and why there is none."""
    try:
        import tf2_ros
    except ImportError as err:
        return None, (f'tf2_ros is not importable here ({err}): plans in another frame are '
                      'not transformed (on a ROS install: the ros-jazzy-tf2-ros package)')
    return TfLookup(node, tf2_ros), ''
