"""
The harness node: the interposer on the controller's inputs and output, and its clients.

The controller's inputs and output run through the interposer (the node ``fault_harness``):
``ground_truth -> faults/pose``, ``odom -> faults/odom``, ``reference -> faults/reference``,
``faults/accel_cmd -> accel_cmd`` (:data:`STREAMS`; the controller is remapped onto it with
:data:`CONTROLLER_REMAPS`).  It passes every message on unchanged until an injector gives a
stream a :class:`~wheelchair_control.faults.filters.Filter` that drops, delays, corrupts,
reorders, re-stamps or repeats them.  It also takes the controller's tracking error and holds
the service clients the campaign's requests go through.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from geometry_msgs.msg import AccelStamped, Vector3Stamped
from lifecycle_msgs.srv import ChangeState
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_srvs.srv import SetBool, Trigger

from wheelchair_control.faults.filters import Filter
from wheelchair_control.nodes.common import reliable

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
