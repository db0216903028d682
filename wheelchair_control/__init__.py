"""
Adaptive trajectory tracking for a rear-driven powered wheelchair.

Layers, one direction only:

- ``wheelchair_control.core``: control laws, trajectories, platform models, metrics and the
  parameter spec.  No rclpy, no message packages.
- ``wheelchair_control.can``: CiA 402 / CANopen protocol mapping and simulated drives (canopen and
  python-can, no rclpy).
- ``wheelchair_control.offline``: bag replay, identification and tuning (rosbags, no rclpy).
- ``wheelchair_control.cli``: argparse front ends of the ROS-free tools.
- ``wheelchair_control.nodes``: the rclpy nodes; with ``faults``, the only layers that import
  ROS.
- ``wheelchair_control.faults``: the fault campaign over the nodes (its chain, injectors,
  classes and runner; its report is ROS-free, in ``core`` and ``offline``).
"""

__version__ = '0.1.0'
