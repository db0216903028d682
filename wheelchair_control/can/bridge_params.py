"""
Parameters of the ``can_bridge`` node: the spec (one source of truth) and the typed config.

:data:`CAN_BRIDGE` is the :class:`~wheelchair_control.core.params.NodeSpec` that the node turns
into ROS parameter descriptors and that ``config/can_bridge*.yaml`` are checked against.
:func:`bridge_config` turns resolved values into a frozen :class:`BridgeConfig` of the CAN
layer's own types, or raises :class:`ConfigError` naming the parameter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from wheelchair_control.can import units
from wheelchair_control.can.cia402 import Mode
from wheelchair_control.can.drive import DriveConfig
from wheelchair_control.can.joystick import JoystickConfig
from wheelchair_control.can.limiter import AxisLimits, BodyLimits
from wheelchair_control.can.odometry import OdometryNoise
from wheelchair_control.can.torque_loop import check_params as check_torque_params
from wheelchair_control.can.units import DriveGeometry, TorqueModel
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.param_specs import CONTROLLER
from wheelchair_control.core.params import NodeSpec, ParamSpec

NODE_NAME = 'can_bridge'

INTERFACES = ('socketcan', 'virtual', 'pcan', 'kvaser', 'slcan', 'ixxat', 'vector', 'remote')
#: Shortest RPDO deadline, in SYNC periods: a setpoint late by a period or one lost frame is
#: ridden through.
RPDO_TIMEOUT_MIN_PERIODS = 3
#: Floors of the deceleration limits (the watchdog's, ~/halt's and ~/disable's ramps), linear
#: [m/s^2] and angular [rad/s^2]: no value a user can set makes a ramped stop longer than the
#: bound these give (issue 15: 0.001 made a stop from 0.99 m/s take 120 s and 112 m).
MIN_DECELERATION = {'linear.x': 0.5, 'angular.z': 1.0}
#: Floors of the jerk limits, linear [m/s^3] and angular [rad/s^3] (0.001: 58 s and 31 m).
MIN_JERK = {'linear.x': 1.0, 'angular.z': 2.0}
#: Longest command timeout [s]: the watchdog's detection time, in every stop distance.
MAX_CMD_TIMEOUT_S = 1.0

MODES = {'profile_velocity': Mode.PROFILE_VELOCITY,
         'cyclic_sync_velocity': Mode.CYCLIC_SYNC_VELOCITY,
         'profile_torque': Mode.PROFILE_TORQUE}


def _axis(prefix: str, unit: str, vmax: float, vmin: float, amax: float, dmax: float,
          jmax: float) -> tuple[ParamSpec, ...]:
    what = 'linear velocity' if unit == 'm' else 'angular velocity'
    axis = prefix.removeprefix('limits.')
    return (
        ParamSpec(f'{prefix}.max_velocity', 'double', vmax, f'highest {what}', f'{unit}/s',
                  min_value=1e-3, max_value=10.0),
        ParamSpec(f'{prefix}.min_velocity', 'double', vmin,
                  f'lowest {what} (reverse limit, <= 0; 0 forbids reversing)', f'{unit}/s',
                  min_value=-10.0, max_value=0.0),
        ParamSpec(f'{prefix}.max_acceleration', 'double', amax,
                  f'highest rate of increase of |{what}|', f'{unit}/s^2',
                  min_value=1e-3, max_value=50.0),
        ParamSpec(f'{prefix}.max_deceleration', 'double', dmax,
                  f'highest rate of decrease of |{what}|, also the ramp of every stop (its '
                  'floor bounds the stop)', f'{unit}/s^2', min_value=MIN_DECELERATION[axis],
                  max_value=50.0),
        ParamSpec(f'{prefix}.max_jerk', 'double', jmax, f'highest jerk of the {what} (its '
                  'floor bounds a stop)', f'{unit}/s^3', min_value=MIN_JERK[axis],
                  max_value=1000.0),
    )


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec('autostart', 'bool', False,
              'configure and activate the lifecycle node at start-up', read_only=True),
    ParamSpec('can.interface', 'string', 'socketcan', 'python-can interface',
              choices=INTERFACES, read_only=True),
    ParamSpec('can.channel', 'string', 'can0', 'python-can channel (can0, a virtual name)',
              read_only=True),
    ParamSpec('can.bitrate', 'int', 500000,
              'CAN bit rate (set on the link for socketcan)', 'bit/s',
              min_value=10000, max_value=1000000, read_only=True),
    ParamSpec('can.master_node_id', 'int', 127,
              'node id of the heartbeat that the bridge produces', min_value=1, max_value=127,
              read_only=True),
    ParamSpec('can.sync_rate_hz', 'double', 100.0,
              'SYNC and setpoint rate (the control period of the drives)', 'Hz',
              min_value=10.0, max_value=1000.0, read_only=True),
    ParamSpec('realtime.priority', 'int', 0,
              'SCHED_FIFO priority of the SYNC thread (1-98; 0: normal scheduling), the other '
              "threads of the bridge's process one below (they may hold the GIL the SYNC step "
              'needs); without the right (limits.conf rtprio, systemd LimitRTPRIO) a warning, '
              'never a crash',
              min_value=0, max_value=98, read_only=True),
    ParamSpec('realtime.cpu', 'int', -1, 'CPU the SYNC thread is pinned to (-1: any)',
              min_value=-1, max_value=1023, read_only=True),
    ParamSpec('can.heartbeat_period_s', 'double', 0.05, 'period of the bridge heartbeat', 's',
              min_value=0.01, max_value=1.0, read_only=True),
    ParamSpec('drives.left.node_id', 'int', 1, 'CANopen node id of the left drive',
              min_value=1, max_value=127, read_only=True),
    ParamSpec('drives.right.node_id', 'int', 2, 'CANopen node id of the right drive',
              min_value=1, max_value=127, read_only=True),
    ParamSpec('drives.left.inverted', 'bool', False,
              'the left drive counts backwards when its wheel turns forward', read_only=True),
    ParamSpec('drives.right.inverted', 'bool', False,
              'the right drive counts backwards when its wheel turns forward', read_only=True),
    ParamSpec('drives.mode', 'string', 'cyclic_sync_velocity',
              'CiA 402 mode of operation; profile_torque: the bridge closes a speed loop on '
              'the measured wheel speeds around the nominal torque.* model (torque.speed_*), '
              'holds the chair at rest and brakes an over-speed wheel (refused unless '
              'drives.allow_profile_torque)', choices=tuple(MODES), read_only=True),
    ParamSpec('drives.allow_profile_torque', 'bool', False,
              'accept drives.mode profile_torque: in mode 4 a drive stops by itself (bridge '
              'heartbeat lost, bus-off) by cutting its torque, so the chair coasts unless its '
              'brakes engage; for a test stand, not for a chair with an occupant',
              read_only=True),
    ParamSpec('drives.heartbeat_period_ms', 'int', 50, 'heartbeat period of each drive (0x1017)',
              'ms', min_value=10, max_value=1000, read_only=True),
    ParamSpec('drives.heartbeat_timeout_s', 'double', 0.3,
              'a drive whose heartbeat or TPDO is older than this is lost (both drives stop)',
              's',
              min_value=0.02, max_value=5.0, read_only=True),
    ParamSpec('drives.master_heartbeat_timeout_ms', 'int', 300,
              'the drives stop by themselves when the bridge heartbeat is older (0x1016)', 'ms',
              min_value=20, max_value=5000, read_only=True),
    ParamSpec('drives.rpdo_timeout_ms', 'int', 100,
              'the drives stop by themselves when no setpoint (RPDO1) came for this long '
              '(0x1400:5, CiA 301 deadline monitoring, EMCY 0x8250); at least 3 SYNC periods, '
              'cannot be disabled; 100 ms is 10 periods at 100 Hz', 'ms',
              min_value=1, max_value=5000, read_only=True),
    ParamSpec('drives.profile_acceleration', 'double', 15.0,
              'wheel acceleration and deceleration of profile velocity mode (0x6083/0x6084)',
              'rad/s^2', min_value=0.1, max_value=500.0, read_only=True),
    ParamSpec('drives.quick_stop_deceleration', 'double', 15.0,
              'wheel deceleration of a quick stop (0x6085); 15 rad/s^2 on 0.17 m wheels is '
              '2.6 m/s^2, firm for a seated person', 'rad/s^2', min_value=0.1,
              max_value=500.0, read_only=True),
    ParamSpec('drives.boot_timeout_s', 'double', 2.0,
              'time for a drive to send its boot-up message after an NMT reset', 's',
              min_value=0.1, max_value=30.0, read_only=True),
    ParamSpec('drives.enable_timeout_s', 'double', 1.0,
              'time for both drives to reach Operation Enabled after a request', 's',
              min_value=0.05, max_value=10.0),
    ParamSpec('geometry.left_wheel_radius', 'double', 0.17, 'rolling radius of the left wheel',
              'm', min_value=0.02, max_value=1.0, read_only=True),
    ParamSpec('geometry.right_wheel_radius', 'double', 0.17,
              'rolling radius of the right wheel', 'm', min_value=0.02, max_value=1.0,
              read_only=True),
    ParamSpec('geometry.wheel_separation', 'double', 0.55,
              'distance between the wheel contact points', 'm', min_value=0.1, max_value=3.0,
              read_only=True),
    ParamSpec('geometry.gear_ratio', 'double', 20.0, 'motor revolutions per wheel revolution',
              min_value=0.1, max_value=1000.0, read_only=True),
    ParamSpec('geometry.encoder_counts_per_rev', 'int', 4096,
              'encoder increments per motor revolution (checked against 0x608F)', 'inc/rev',
              min_value=1, max_value=1 << 24, read_only=True),
    ParamSpec('torque.mass', 'double', 120.0, 'nominal mass of chair and user (mode 4 only)',
              'kg', min_value=1.0, max_value=1000.0, read_only=True),
    ParamSpec('torque.yaw_inertia', 'double', 8.0,
              'nominal yaw inertia about C (mode 4 only)', 'kg m^2', min_value=0.01,
              max_value=1000.0, read_only=True),
    ParamSpec('torque.motor_rated_torque', 'double', 2.0,
              'motor rated torque, the 1000 per mille of 0x6071 (mode 4 only)', 'N m',
              min_value=0.01, max_value=1000.0, read_only=True),
    ParamSpec('torque.speed_kp', 'double', units.SPEED_KP_PER_S,
              'mode 4 speed loop: body acceleration per speed error, linear and angular; at '
              'most 0.25 * can.sync_rate_hz', '1/s', min_value=1.0, max_value=100.0,
              read_only=True),
    ParamSpec('torque.speed_ki', 'double', units.SPEED_KI_PER_S2,
              'mode 4 speed loop: acceleration per integrated speed error; on a slope theta '
              'the chair is held g sin(theta) / speed_ki down from where the loop took it '
              'over (1.1 cm at 4 degrees); at most speed_kp^2 / 2', '1/s^2', min_value=1.0,
              max_value=1000.0, read_only=True),
    ParamSpec('torque.max_torque', 'int', units.MAX_TORQUE_PERMILLE,
              'mode 4 torque limit of the speed loop and of the over-speed braking',
              'per mille of rated torque', min_value=1, max_value=1000, read_only=True),
    ParamSpec('torque.overspeed_margin', 'double', units.OVERSPEED_MARGIN_RAD_S,
              'mode 4: a wheel faster than limits.wheel.max_velocity plus this gets full '
              'braking torque; a wheel this far off its setpoint at the torque limit is '
              'lagging', 'rad/s', min_value=0.1, max_value=50.0, read_only=True),
    ParamSpec('torque.overspeed_fault_margin', 'double', units.OVERSPEED_FAULT_MARGIN_RAD_S,
              'mode 4: a wheel faster than limits.wheel.max_velocity plus this latches FAULT '
              '(more than torque.overspeed_margin)', 'rad/s', min_value=0.2, max_value=100.0,
              read_only=True),
    ParamSpec('torque.overspeed_fault_time_s', 'double', units.OVERSPEED_FAULT_TIME_S,
              'mode 4: a wheel over the braking bound, or lagging at the torque limit, for '
              'longer than this latches FAULT', 's',
              min_value=0.01, max_value=5.0, read_only=True),
    *_axis('limits.linear.x', 'm', 1.2, -0.4, 0.8, 1.5, 5.0),
    *_axis('limits.angular.z', 'rad', 1.5, -1.5, 2.0, 3.0, 20.0),
    ParamSpec('limits.wheel.max_velocity', 'double', 8.0,
              'highest wheel speed; both wheels are scaled together above it', 'rad/s',
              min_value=0.1, max_value=200.0, read_only=True),
    ParamSpec('cmd_timeout_s', 'double', 0.25,
              'a command is fresh for this long from its stamp; none fresh while moving: '
              'stopped at once (latched), ramp to zero at the deceleration limits, then quick '
              'stop (cannot be disabled)', 's', min_value=0.01, max_value=MAX_CMD_TIMEOUT_S,
              read_only=True),
    ParamSpec('cmd_max_age_s', 'double', 0.5,
              'commands stamped longer ago than this are refused and counted', 's',
              min_value=0.001, max_value=10.0),
    ParamSpec('cmd_max_future_s', 'double', 0.05,
              'commands stamped further in the future than this are refused and counted', 's',
              min_value=0.0, max_value=1.0),
    ParamSpec('accel_cmd.period_s', 'double', 0.1,
              "how long one accel_cmd acts from its arrival at most (the controller's "
              'control_period_s); a command that is late leaves the wheels at their velocity, '
              'not accelerating; one that is early gets what its predecessor still owed',
              's', min_value=0.001, max_value=1.0),
    ParamSpec('cmd_vel.enabled', 'bool', True,
              'accept velocity commands on cmd_vel (accel_cmd wins while fresh; a deflected '
              'joystick wins over both)', read_only=True),
    ParamSpec('cmd_vel.stamped', 'bool', True,
              'cmd_vel is geometry_msgs/TwistStamped (its stamp judged); false: plain Twist, as '
              'Nav2 Jazzy publishes it by default (its enable_stamped_cmd_vel false), stamped '
              'on arrival, so only the arrival timeout judges it', read_only=True),
    ParamSpec('joystick.enabled', 'bool', True,
              "take the occupant's joystick (sensor_msgs/Joy on joy, TwistStamped on "
              'joystick): a deflection beyond the deadband takes over from autonomy (run state '
              'manual) until ~/enable with the stick neutral', read_only=True),
    ParamSpec('joystick.axis_linear', 'int', 1, 'index in Joy.axes of the forward axis',
              min_value=0, max_value=63),
    ParamSpec('joystick.axis_angular', 'int', 0, 'index in Joy.axes of the turn (left) axis',
              min_value=0, max_value=63),
    ParamSpec('joystick.scale_linear', 'double', 1.0,
              'factor of the forward axis; -1.0 flips an axis that counts backwards',
              min_value=-1.0, max_value=1.0),
    ParamSpec('joystick.scale_angular', 'double', 1.0,
              'factor of the turn axis; -1.0 flips an axis that counts to the right',
              min_value=-1.0, max_value=1.0),
    ParamSpec('joystick.deadband', 'double', 0.1,
              'deflection (fraction of full) under which the stick is neutral; a twist on '
              'joystick within this fraction of the maximum speeds is neutral too',
              min_value=0.0, max_value=0.9),
    ParamSpec('joystick.max_linear_velocity', 'double', 0.6,
              "the user's maximum speed at full deflection (then the limits.* apply)", 'm/s',
              min_value=0.01, max_value=10.0),
    ParamSpec('joystick.max_angular_velocity', 'double', 0.8,
              "the user's maximum turn rate at full deflection (then the limits.* apply)",
              'rad/s', min_value=0.01, max_value=10.0),
    ParamSpec('joystick.deadman_button', 'int', -1,
              'index in Joy.buttons of a button that must be held for the stick to drive '
              '(released: neutral); -1: none', min_value=-1, max_value=127),
    ParamSpec('frames.odom', 'string', 'odom',
              'frame id of the odometry, the parent of the odom -> base TF (REP 105)'),
    ParamSpec('frames.base', 'string', 'base_link',
              'child frame id of the odometry and of the TF (REP 105)'),
    ParamSpec('tf.publish', 'bool', True,
              'publish odom -> base on /tf from the odometry (where tf2_msgs is importable); '
              'false when an EKF (robot_localization) owns that transform', read_only=True),
    ParamSpec('joints.left', 'string', 'left_wheel_joint', 'joint name of the left wheel'),
    ParamSpec('joints.right', 'string', 'right_wheel_joint', 'joint name of the right wheel'),
    ParamSpec('odom.wheel_variance_per_m', 'double', 1e-4,
              'variance of a wheel travel per metre travelled (odometry covariance)', 'm',
              min_value=0.0, max_value=1.0),
    ParamSpec('diagnostics_rate_hz', 'double', 2.0, 'rate of /diagnostics', 'Hz',
              min_value=0.1, max_value=50.0, read_only=True),
    ParamSpec('recover.max_attempts', 'int', 3,
              'fault resets that one ~/recover call tries before it reports failure',
              min_value=1, max_value=10),
)


def _check_cross(values: Mapping[str, Any]) -> None:
    ids = {'drives.left.node_id': values['drives.left.node_id'],
           'drives.right.node_id': values['drives.right.node_id'],
           'can.master_node_id': values['can.master_node_id']}
    if len(set(ids.values())) != 3:
        raise ConfigError('parameters drives.left.node_id, drives.right.node_id and '
                          f'can.master_node_id must differ, got {ids}')
    for name in ('frames.odom', 'frames.base', 'joints.left', 'joints.right'):
        if not values[name].strip():
            raise ConfigError(f'parameter {name} must not be empty')
    if values['frames.odom'] == values['frames.base']:
        raise ConfigError('parameters frames.odom and frames.base must differ, both are '
                          f'{values["frames.odom"]!r} (odom -> base would be a loop)')
    if values['joints.left'] == values['joints.right']:
        raise ConfigError('parameters joints.left and joints.right must differ, both are '
                          f'{values["joints.left"]!r}')
    if values['joystick.axis_linear'] == values['joystick.axis_angular']:
        raise ConfigError('parameters joystick.axis_linear and joystick.axis_angular must differ, '
                          f'both are {values["joystick.axis_linear"]}')
    for name in ('joystick.scale_linear', 'joystick.scale_angular'):
        if values[name] == 0.0:
            raise ConfigError(f'parameter {name} must not be 0 (the axis would never move the '
                              'chair)')
    if values['drives.mode'] == 'profile_torque' and not values['drives.allow_profile_torque']:
        raise ConfigError('parameter drives.mode profile_torque is refused unless '
                          'drives.allow_profile_torque is true: a drive that stops by itself '
                          'in mode 4 (the bridge heartbeat lost, bus-off) only cuts its torque '
                          'and the chair coasts (the search over fault schedules: 18 of 400 '
                          'schedules broke a stop invariant in this mode, see RELIABILITY.md)')
    period_s = 1.0 / values['can.sync_rate_hz']
    if values['cmd_timeout_s'] < 2.0 * period_s:
        raise ConfigError(f'parameter cmd_timeout_s ({values["cmd_timeout_s"]:g} s) must be at '
                          f'least two SYNC periods ({2 * period_s:g} s)')
    if values['drives.heartbeat_timeout_s'] * 1000.0 < 2.0 * values['drives.heartbeat_period_ms']:
        raise ConfigError('parameter drives.heartbeat_timeout_s must be at least twice '
                          'drives.heartbeat_period_ms')
    if values['drives.master_heartbeat_timeout_ms'] < 2000.0 * values['can.heartbeat_period_s']:
        raise ConfigError('parameter drives.master_heartbeat_timeout_ms must be at least twice '
                          'can.heartbeat_period_s')
    rpdo_min_ms = RPDO_TIMEOUT_MIN_PERIODS * 1000.0 * period_s
    if values['drives.rpdo_timeout_ms'] < rpdo_min_ms - 1e-9:
        raise ConfigError(f'parameter drives.rpdo_timeout_ms ({values["drives.rpdo_timeout_ms"]} '
                          f'ms) must be at least {RPDO_TIMEOUT_MIN_PERIODS} SYNC periods '
                          f'({rpdo_min_ms:g} ms at can.sync_rate_hz '
                          f'{values["can.sync_rate_hz"]:g} Hz): one late or lost setpoint must '
                          'not stop the chair')


CAN_BRIDGE = NodeSpec(NODE_NAME, PARAMS, cross_checks=(_check_cross, check_torque_params))


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge needs, in the CAN layer's types (built by :func:`bridge_config`)."""

    interface: str
    channel: str
    bitrate: int
    master_node_id: int
    sync_period_s: float
    realtime_priority: int
    realtime_cpus: tuple[int, ...]
    heartbeat_period_s: float
    geometry: DriveGeometry
    limits: BodyLimits
    torque: TorqueModel
    left: DriveConfig
    right: DriveConfig
    drive_heartbeat_timeout_s: float
    boot_timeout_s: float
    enable_timeout_s: float
    cmd_timeout_s: float
    cmd_max_age_s: float
    cmd_max_future_s: float
    cmd_vel_enabled: bool
    cmd_vel_stamped: bool
    accel_cmd_period_s: float
    odom_noise: OdometryNoise
    joystick_enabled: bool
    joystick: JoystickConfig
    odom_frame: str
    base_frame: str
    tf_publish: bool
    left_joint: str
    right_joint: str
    diagnostics_period_s: float
    recover_max_attempts: int

    @property
    def mode(self) -> Mode:
        """Return the drives' mode of operation."""
        return self.left.mode


def _axis_limits(values: Mapping[str, Any], prefix: str) -> AxisLimits:
    try:
        return AxisLimits(max_velocity=values[f'{prefix}.max_velocity'],
                          min_velocity=values[f'{prefix}.min_velocity'],
                          max_acceleration=values[f'{prefix}.max_acceleration'],
                          max_deceleration=values[f'{prefix}.max_deceleration'],
                          max_jerk=values[f'{prefix}.max_jerk'])
    except ConfigError as err:
        raise ConfigError(f'parameters {prefix}.*: {err}') from err


def bridge_config(values: Mapping[str, Any]) -> BridgeConfig:
    """
    Check ``values`` against :data:`CAN_BRIDGE` and build the typed configuration.

    Parameters
    ----------
    values:
        Parameter values by dotted name (missing ones take their default; unknown names such as
        ``use_sim_time`` are ignored).

    Raises
    ------
    ConfigError
        With a message that names the offending parameter.

    """
    v: dict[str, Any] = CAN_BRIDGE.resolve(values, allow_unknown=True)  # checked: typed
    geometry = DriveGeometry(
        left_wheel_radius_m=v['geometry.left_wheel_radius'],
        right_wheel_radius_m=v['geometry.right_wheel_radius'],
        wheel_separation_m=v['geometry.wheel_separation'], gear_ratio=v['geometry.gear_ratio'],
        encoder_counts_per_rev=v['geometry.encoder_counts_per_rev'],
        left_inverted=v['drives.left.inverted'], right_inverted=v['drives.right.inverted'])
    limits = BodyLimits(_axis_limits(v, 'limits.linear.x'), _axis_limits(v, 'limits.angular.z'),
                        v['limits.wheel.max_velocity'])
    per_rad = geometry.counts_per_wheel_rad
    mode = MODES[v['drives.mode']]

    def drive(side: str) -> DriveConfig:
        return DriveConfig(
            node_id=v[f'drives.{side}.node_id'], name=side, mode=mode,
            master_node_id=v['can.master_node_id'],
            master_heartbeat_timeout_ms=v['drives.master_heartbeat_timeout_ms'],
            heartbeat_period_ms=v['drives.heartbeat_period_ms'],
            profile_acceleration_inc_s2=int(round(v['drives.profile_acceleration'] * per_rad)),
            profile_deceleration_inc_s2=int(round(v['drives.profile_acceleration'] * per_rad)),
            quick_stop_deceleration_inc_s2=int(round(v['drives.quick_stop_deceleration']
                                                     * per_rad)),
            encoder_counts_per_rev=v['geometry.encoder_counts_per_rev'],
            rpdo_timeout_ms=v['drives.rpdo_timeout_ms'])

    return BridgeConfig(
        interface=v['can.interface'], channel=v['can.channel'], bitrate=v['can.bitrate'],
        master_node_id=v['can.master_node_id'], sync_period_s=1.0 / v['can.sync_rate_hz'],
        realtime_priority=v['realtime.priority'],
        realtime_cpus=(() if v['realtime.cpu'] < 0 else (v['realtime.cpu'],)),
        heartbeat_period_s=v['can.heartbeat_period_s'], geometry=geometry, limits=limits,
        torque=TorqueModel(v['torque.mass'], v['torque.yaw_inertia'],
                           v['torque.motor_rated_torque'], v['torque.speed_kp'],
                           v['torque.speed_ki'], v['torque.max_torque'],
                           v['torque.overspeed_margin'], v['torque.overspeed_fault_margin'],
                           v['torque.overspeed_fault_time_s']),
        left=drive('left'), right=drive('right'),
        drive_heartbeat_timeout_s=v['drives.heartbeat_timeout_s'],
        boot_timeout_s=v['drives.boot_timeout_s'], enable_timeout_s=v['drives.enable_timeout_s'],
        cmd_timeout_s=v['cmd_timeout_s'], cmd_max_age_s=v['cmd_max_age_s'],
        cmd_max_future_s=v['cmd_max_future_s'], cmd_vel_enabled=v['cmd_vel.enabled'],
        cmd_vel_stamped=v['cmd_vel.stamped'],
        accel_cmd_period_s=v['accel_cmd.period_s'],
        odom_noise=OdometryNoise(k_wheel_m=v['odom.wheel_variance_per_m']),
        joystick_enabled=v['joystick.enabled'], joystick=JoystickConfig(
            axis_linear=v['joystick.axis_linear'], axis_angular=v['joystick.axis_angular'],
            scale_linear=v['joystick.scale_linear'], scale_angular=v['joystick.scale_angular'],
            deadband=v['joystick.deadband'], deadman_button=v['joystick.deadman_button'],
            max_linear_velocity_m_s=v['joystick.max_linear_velocity'],
            max_angular_velocity_rad_s=v['joystick.max_angular_velocity']),
        odom_frame=v['frames.odom'], base_frame=v['frames.base'], tf_publish=v['tf.publish'],
        left_joint=v['joints.left'],
        right_joint=v['joints.right'], diagnostics_period_s=1.0 / v['diagnostics_rate_hz'],
        recover_max_attempts=v['recover.max_attempts'])


#: The controller's parameters that must equal the bridge's (controller name: bridge name): the
#: velocity the controller predicts for a stop without odometry follows the bridge's jerk limit.
CONTROLLER_FOLLOWS_BRIDGE = {'limits.linear.max_jerk': 'limits.linear.x.max_jerk',
                             'limits.angular.max_jerk': 'limits.angular.z.max_jerk'}


def check_controller_matches_bridge(controller: Mapping[str, Any],
                                    bridge: Mapping[str, Any]) -> None:
    """
    Raise ConfigError unless the controller's copy of the bridge's limits equals the bridge's.

    Both mappings are a node's parameters as its params file gives them; a name a file leaves
    out takes its spec's default.  What a chair launch checks before it starts the nodes.
    """
    defaults = {'controller': CONTROLLER.by_name(), 'can_bridge': CAN_BRIDGE.by_name()}
    for mine, theirs in CONTROLLER_FOLLOWS_BRIDGE.items():
        ours = float(controller.get(mine, defaults['controller'][mine].default))
        bridge_value = float(bridge.get(theirs, defaults['can_bridge'][theirs].default))
        if ours != bridge_value:
            raise ConfigError(
                f"parameter '{mine}' of the controller ({ours:g}) differs from the bridge's "
                f"'{theirs}' ({bridge_value:g}): the controller's braking prediction without "
                'odometry follows the jerk limit the bridge applies; set both to the same value')
