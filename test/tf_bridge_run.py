"""
The two processes of ``test_bridge_tf.py`` (run with ``tf2_msgs`` on the path).

``bridge CHANNEL [--no-tf]``
    Two simulated drives on python-can's in-process ``virtual`` bus and the real ``can_bridge``
    node (autostart), until SIGTERM or SIGINT.
``listen SECONDS OUT.json``
    A probe node in its own process: publishes a deflected ``sensor_msgs/Joy`` at 50 Hz (so the
    bridge drives the chair forward and to the left), records ``/tf`` and ``odom``, and writes
    them to ``OUT.json`` after ``SECONDS`` [s] of driving.
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import sys
import time
from typing import Any


#: How long the probe's stick stays at rest after the bridge is enabled [s].
NEUTRAL_S = 0.5


def run_bridge(channel: str, tf_publish: bool) -> int:
    """Run the drives and the bridge until SIGTERM; return the exit code."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from wheelchair_control.can.sim_drive import SimDriveParams
    from wheelchair_control.can.sim_drives import start_sim_drives
    from wheelchair_control.nodes.can_bridge import CanBridge

    sim = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                    SimDriveParams(mounted_inverted=True)])
    rclpy.init()
    overrides = {'autostart': True, 'can.interface': 'virtual', 'can.channel': channel,
                 'drives.right.inverted': True, 'drives.heartbeat_timeout_s': 1.0,
                 'drives.master_heartbeat_timeout_ms': 1000, 'drives.rpdo_timeout_ms': 1000,
                 'cmd_timeout_s': 0.6, 'tf.publish': tf_publish}
    node = CanBridge(parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    print(f'bridge up, tf publisher: {node.tf_pub is not None}', flush=True)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        sim.stop()
    return 0


def run_listener(seconds: float, out: Path) -> int:
    """Drive by Joy for ``seconds`` [s], record /tf and odom, write them to ``out``."""
    import rclpy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Joy
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from wheelchair_control.nodes.common import latched

    rclpy.init()
    node = rclpy.create_node('tf_probe')
    record: dict[str, list[Any]] = {'tf': [], 'odom': [], 'states': []}

    def stamp(header: Any) -> float:
        return header.stamp.sec + header.stamp.nanosec * 1e-9

    def on_tf(msg: TFMessage) -> None:
        for t in msg.transforms:
            r, p = t.transform.rotation, t.transform.translation
            record['tf'].append({'stamp': stamp(t.header), 'parent': t.header.frame_id,
                                 'child': t.child_frame_id, 'x': p.x, 'y': p.y, 'z': p.z,
                                 'q': [r.x, r.y, r.z, r.w]})

    def on_odom(msg: Odometry) -> None:
        pose = msg.pose.pose
        record['odom'].append({'stamp': stamp(msg.header), 'parent': msg.header.frame_id,
                               'child': msg.child_frame_id, 'x': pose.position.x,
                               'y': pose.position.y,
                               'q': [pose.orientation.x, pose.orientation.y,
                                     pose.orientation.z, pose.orientation.w]})

    node.create_subscription(TFMessage, '/tf', on_tf, 100)
    node.create_subscription(Odometry, 'odom', on_odom, 100)
    node.create_subscription(String, 'bridge_state', lambda m: record['states'].append(m.data),
                             latched())
    joy = node.create_publisher(Joy, 'joy', 10)
    started = None
    enabled_at = None
    deadline = time.monotonic() + 60.0  # discovery and the drives' start on a loaded machine
    while time.monotonic() < deadline:
        if enabled_at is None and record['states'] and record['states'][-1] == 'enabled':
            enabled_at = time.monotonic()
        msg = Joy()
        msg.header.stamp = node.get_clock().now().to_msg()
        # at rest until the bridge is enabled and has seen it so (a stick drives only once it
        # was seen neutral), then turn left, full forward
        touched = enabled_at is not None and time.monotonic() - enabled_at > NEUTRAL_S
        msg.axes = [0.5, 1.0] if touched else [0.0, 0.0]
        joy.publish(msg)
        end = time.monotonic() + 0.02
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.005)
        if started is None and record['states'] and record['states'][-1] == 'manual':
            started = time.monotonic()
        if started is not None and time.monotonic() - started > seconds:
            break
    out.write_text(json.dumps(record), encoding='utf-8')
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if started is not None else 3


def main(argv: list[str]) -> int:
    """Dispatch ``bridge`` or ``listen``."""
    if argv[0] == 'bridge':
        return run_bridge(argv[1], tf_publish='--no-tf' not in argv)
    return run_listener(float(argv[1]), Path(argv[2]))


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
