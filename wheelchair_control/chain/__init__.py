"""
A deterministic simulator of the whole safety chain, and a search over fault schedules.

ROS-free: the trajectory publisher's core, :class:`~wheelchair_control.core.control_loop
.ControlLoop`, :class:`~wheelchair_control.can.bridge_core.BridgeCore` with the joystick gate,
two :class:`~wheelchair_control.can.drive_model.DriveModel` s and the chair, stepped on one
fake clock with per-component clock offsets and steps (:mod:`.clocks`), the CAN frames and
ROS messages between them through fault filters (:mod:`.streams`, :mod:`.bus`).  A fault
schedule is data (:mod:`.schedule`); :mod:`.sim` runs one, :mod:`.invariants` checks the
safety invariants at every tick, :mod:`.search` runs many.
"""
