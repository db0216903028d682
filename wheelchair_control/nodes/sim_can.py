"""
The ``sim-can`` back-end of ``wheelchair-bringup``: the chain a chair runs, without hardware.

``accel_cmd`` -> the real :class:`~wheelchair_control.nodes.can_bridge.CanBridge` (lifecycle,
limits, watchdog, SYNC at 100 Hz) -> CANopen frames on python-can's in-process ``virtual`` bus
-> two simulated CiA 402 drives (:mod:`wheelchair_control.can.sim_drive`) -> their wheel speeds
move a :class:`~wheelchair_control.core.wheel_platform.WheelDrivenPlatform` (true radii, the
bias of the ``sim_platform`` parameters on the motion) -> ``ground_truth`` for the controller's
``pose``; the bridge turns the drives' encoder counts into ``odom``.

Everything runs on the wall clock (the bridge and the drives do), so ``sim-can`` is always a
real-time run.  :class:`SimChair` is an in-process component of the bring-up, not an
executable: its configuration comes from the resolved ``sim_platform`` and ``can_bridge``
parameters.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import threading
import time
from typing import Any

from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time

from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.can.sim_drives import start_sim_drives
from wheelchair_control.core.config import bias_config
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.wheel_platform import WheelDrivenPlatform, WheelPlatformConfig
from wheelchair_control.nodes.backend import BackendSetup
from wheelchair_control.nodes.can_bridge import CanBridge
from wheelchair_control.nodes.common import reliable
from wheelchair_control.nodes.conversions import platform_odometry

#: Rate of the physics thread that steps drives and platform [Hz].
PHYSICS_RATE_HZ = 500.0
#: Time to wait for the physics thread to stop [s].
THREAD_STOP_TIMEOUT_S = 2.0
#: The bridge's params file used unless the bring-up's files set ``can_bridge``.
DEFAULT_BRIDGE_FILE = 'can_bridge_sim.yaml'
#: Command watchdog of the simulated bring-up [s].  The bridge is enabled before the
#: trajectory publisher and the controller are built in the same process; on a loaded machine
#: the first command can come later than the chair's 0.25 s, the watchdog then quick-stops the
#: idle drives and re-enabling them on that first command costs the start of the run.  The
#: watchdog itself is tested with the chair's value (test_can_bridge_node.py).
SIM_CMD_TIMEOUT_S = 1.0
#: Heartbeat timeouts of the simulated bring-up, both ways [s].  The drives run in the bridge's
#: process here, so a stall of that process (seen here at 0.3 s on a loaded shared machine)
#: stops the drives' heartbeats and the bridge's at once and looks like a lost drive; on a chair
#: the drives are hardware of their own.  The chair's 0.3 s is tested in test_can_bridge_node.py.
SIM_HEARTBEAT_TIMEOUT_S = 1.0


class SimChair(Node):
    """
    Simulated drives on a virtual bus, and the chair they move; publishes ``ground_truth``.

    Parameters
    ----------
    platform_values:
        Resolved ``sim_platform`` parameters (geometry, bias, seed, initial pose, rate).
    bridge_values:
        Resolved ``can_bridge`` parameters (channel, node ids, inversion, wheel geometry,
        encoder and gear): the drives are built to match the bridge's configuration.
    stamps_follow_clock:
        Stamp ``ground_truth`` on the node clock as read at each sample (a localisation on
        the chair's computer: a step of the computer's clock steps its stamps), instead of
        on one offset to the monotonic clock read at start (stamps exactly on the grid).

    """

    def __init__(self, platform_values: dict[str, Any], bridge_values: dict[str, Any],
                 stamps_follow_clock: bool = False, **kwargs: Any) -> None:
        super().__init__('sim_chair', **kwargs)
        self.stamps_follow_clock = stamps_follow_clock
        left_id = bridge_values['drives.left.node_id']
        right_id = bridge_values['drives.right.node_id']
        self._left_id, self._right_id = left_id, right_id
        self.drives = start_sim_drives(
            bridge_values['can.channel'], [left_id, right_id],
            interface=bridge_values['can.interface'],
            params=[SimDriveParams(mounted_inverted=bridge_values['drives.left.inverted']),
                    SimDriveParams(mounted_inverted=bridge_values['drives.right.inverted'])],
            physics_rate_hz=None,
            encoder_counts_per_rev=bridge_values['geometry.encoder_counts_per_rev'],
            gear_ratio=int(round(bridge_values['geometry.gear_ratio'])))
        period_s = 1.0 / platform_values['rate_hz']
        self.platform = WheelDrivenPlatform(WheelPlatformConfig(
            wheel_radius_left_m=bridge_values['geometry.left_wheel_radius'],
            wheel_radius_right_m=bridge_values['geometry.right_wheel_radius'],
            wheel_separation_m=bridge_values['geometry.wheel_separation'],
            bias=bias_config(platform_values), bias_period_s=period_s,
            external_bias_clock=True),
            seed=platform_values['seed'])
        self.platform.reset(tuple(platform_values['initial_pose']))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        #: Longest wait between two wake-ups of the physics thread since
        #: :meth:`reset_physics_gap` [s]: the simulated hardware's own stall (a rig, not a chair).
        self.physics_gap_max_s = 0.0
        self._truth_pub = self.create_publisher(Odometry, 'ground_truth', reliable(10))
        self._truth_period_ns = int(round(period_s * 1e9))
        self._thread = threading.Thread(target=self._physics, name='sim-chair-physics',
                                        daemon=True)
        self._thread.start()

    def _physics(self) -> None:
        """
        Step the drives and move the platform with their wheel speeds, on the wall clock.

        ``ground_truth`` is sampled on a fixed grid of the physics clock, one sample per
        ``sim_platform`` period, like a localisation source at its own rate: the platform is
        stepped exactly to each grid instant, sampled there, stamped with that instant and
        published from here, so that neither executor load nor a late wake-up of this thread
        moves a sample off the grid.  Each grid instant also starts the bias period of the
        next sample interval, as a ``sim_platform`` step does.  Instants passed while the
        process was stalled are sampled and published in order on the next wake-up, as a
        stalled computer would receive them from a localisation that kept running.
        """
        period = 1.0 / PHYSICS_RATE_HZ
        truth_period_ns = self._truth_period_ns
        # the node clock at each grid instant: one offset to the monotonic clock, read at start,
        # so that the stamps lie on the grid exactly
        offset_ns = self.get_clock().now().nanoseconds - time.monotonic_ns()
        last_ns = time.monotonic_ns()
        next_truth_ns = last_ns
        woke_ns = last_ns
        while not self._stop.wait(period):
            now_ns = time.monotonic_ns()
            self.physics_gap_max_s = max(self.physics_gap_max_s, (now_ns - woke_ns) / 1e9)
            woke_ns = now_ns
            if self.stamps_follow_clock:
                offset_ns = self.get_clock().now().nanoseconds - now_ns
            samples = []
            while next_truth_ns <= now_ns:
                self._advance((next_truth_ns - last_ns) / 1e9)
                last_ns = next_truth_ns
                with self._lock:
                    samples.append((next_truth_ns + offset_ns, self.platform.true_pose(),
                                    self.platform.true_velocity()))
                    self.platform.start_bias_period()
                next_truth_ns += truth_period_ns
            self._advance((now_ns - last_ns) / 1e9)
            last_ns = now_ns
            for stamp_ns, pose, (v, w) in samples:
                stamp = Time(nanoseconds=stamp_ns, clock_type=self.get_clock().clock_type)
                self._truth_pub.publish(platform_odometry(pose, v, w, stamp.to_msg(), 'odom',
                                                          'base_link'))

    def reset_physics_gap(self) -> None:
        """Start a new measurement of :attr:`physics_gap_max_s`."""
        self.physics_gap_max_s = 0.0

    def _advance(self, dt_s: float) -> None:
        """Step the drives and the platform by ``dt_s`` [s] with the drives' wheel speeds."""
        if dt_s <= 0.0:
            return
        self.drives.step(dt_s)
        left = self.drives.drives[self._left_id].wheel_speed_rad_s
        right = self.drives.drives[self._right_id].wheel_speed_rad_s
        with self._lock:
            self.platform.step(dt_s, left, right)

    def true_state(self) -> tuple[Any, tuple[float, float]]:
        """Return the true pose of C and its (v [m/s], omega [rad/s]), read together."""
        with self._lock:
            return self.platform.true_pose(), self.platform.true_velocity()

    def destroy_node(self) -> None:
        """Stop the physics thread and the drives before the node goes."""
        self._stop.set()
        self._thread.join(THREAD_STOP_TIMEOUT_S)
        self.drives.stop()
        super().destroy_node()


def bridge_values(params_files: list[Path], config_dir: Path,
                  controller_values: dict[str, Any]) -> dict[str, Any]:
    """
    Return the bridge's resolved parameters for a simulated run.

    The bring-up's params files win over ``config/can_bridge_sim.yaml``; the channel is made
    unique to this process (the virtual bus is process-wide), the command watchdog and the
    heartbeat timeouts are at least :data:`SIM_CMD_TIMEOUT_S` and :data:`SIM_HEARTBEAT_TIMEOUT_S`
    (one process holds the bridge and the drives), and the bridge's velocity and
    acceleration limits are at least the controller's and its jerk limit lets it reach them
    within one SYNC period, so that the bridge limits only what the controller would not.
    """
    files = [config_dir / DEFAULT_BRIDGE_FILE, *params_files]
    values = params_for_node(files, CAN_BRIDGE.node_name)
    values['autostart'] = True
    values['cmd_timeout_s'] = max(values.get('cmd_timeout_s', 0.0), SIM_CMD_TIMEOUT_S)
    values['drives.heartbeat_timeout_s'] = max(values.get('drives.heartbeat_timeout_s', 0.0),
                                               SIM_HEARTBEAT_TIMEOUT_S)
    values['drives.master_heartbeat_timeout_ms'] = max(
        values.get('drives.master_heartbeat_timeout_ms', 0),
        int(round(SIM_HEARTBEAT_TIMEOUT_S * 1000.0)))
    values['can.interface'] = 'virtual'
    values['can.channel'] = f'sim-can-{os.getpid()}-{time.monotonic_ns()}'
    for axis, ctrl in (('linear.x', 'linear'), ('angular.z', 'angular')):
        for key in ('max_velocity', 'max_acceleration'):
            name = f'limits.{axis}.{key}'
            current = values.get(name, CAN_BRIDGE.by_name()[name].default)
            values[name] = max(current, controller_values[f'limits.{ctrl}.{key}'])
        name = f'limits.{axis}.max_deceleration'
        decel = (controller_values['limits.linear.max_deceleration'] if ctrl == 'linear'
                 else controller_values['limits.angular.max_acceleration'])
        values[name] = max(values.get(name, CAN_BRIDGE.by_name()[name].default), decel)
        # jerk: full acceleration within one SYNC period (what a step of the command needs)
        name = f'limits.{axis}.max_jerk'
        sync_hz = values.get('can.sync_rate_hz', CAN_BRIDGE.by_name()['can.sync_rate_hz'].default)
        jerk = min(values[f'limits.{axis}.max_acceleration'] * sync_hz,
                   CAN_BRIDGE.by_name()[name].max_value or math.inf)
        values[name] = max(values.get(name, CAN_BRIDGE.by_name()[name].default), jerk)
    return CAN_BRIDGE.resolve(values)


def build_sim_can_backend(bringup: BackendSetup, context: Context | None = None
                          ) -> list[Node]:
    """
    Build the ``sim-can`` back-end: the simulated chair and drives, then the CAN bridge.

    The drives must be on the bus before the bridge configures itself; the bridge is returned
    first so that it is destroyed first, ramping the wheels down while the chair still runs.
    """
    values = bridge_values(list(bringup.params_files), config_dir(),
                           bringup.params['controller'])
    chair = SimChair(bringup.params['sim_platform'], values, context=context)
    try:
        bridge = CanBridge(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in values.items()])
    except Exception:
        chair.destroy_node()
        raise
    return [bridge, chair]
