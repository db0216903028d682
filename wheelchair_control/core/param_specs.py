"""
The parameter specs of the nodes: controller, trajectory_publisher, sim_platform.

Defaults are the paper's simulation values (section 4.1); ``config/*_chair.yaml`` holds the
experimental ones (Table 2).  Cross-parameter checks reject combinations that the sampled loop
cannot run (control-notes: the loop diverges once ``dt |v_R| / a`` passes about 1.5-2.3, or at
``K_x dt > 2.4`` or ``a K_y dt > 1.4``); the limits below keep a margin under those.
"""

from __future__ import annotations

from typing import Any, Mapping

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.params import NodeSpec, ParamSpec

#: Largest ``dt |v| / offset`` accepted (divergence starts at about 1.5) [-].
MAX_DT_V_OVER_A = 1.0
#: Largest ``K_x dt`` accepted (divergence at about 2.4) [-].
MAX_KX_DT = 2.0
#: Largest ``a K_y dt`` accepted (divergence at about 1.4) [-].
MAX_A_KY_DT = 1.2

#: Floor of the controller's braking deceleration (limits.linear.max_deceleration) [m/s^2]:
#: issue 15: 0.01 with braking_timeout_s 60 braked for 61 s over 23 m after the pose was lost.
MIN_BRAKING_DECELERATION = 0.5
#: Floor of its angular braking rate (limits.angular.max_acceleration) [rad/s^2].
MIN_BRAKING_ALPHA = 0.5
#: Ceiling of braking_timeout_s [s]: from the wheels' top speed at the floor deceleration
#: (1.36 / 0.5 = 2.7 s) with a margin; then the bridge's watchdog stops the chair.
MAX_BRAKING_TIMEOUT_S = 5.0
#: Ceiling of input_timeout_s [s]: the detection time of a lost pose, odometry or reference.
MAX_INPUT_TIMEOUT_S = 1.0

P = ParamSpec

_GEOMETRY = (
    P('geometry.a_m', 'double', 0.25, 'Offset of the gravity centre G ahead of the wheel-axle '
      'centre C', 'm', 0.01, 2.0, read_only=True),
)

CONTROLLER = NodeSpec('controller', _GEOMETRY + (
    P('controller_type', 'string', 'itc', 'Kinematic law in front of the adaptive controller',
      choices=('itc', 'ktc')),
    P('control_period_s', 'double', 0.1, 'Nominal control period: dt of the first step and of '
      'the stability checks', 's', 0.001, 0.5),
    P('itc.k_x', 'double', 1.0, 'ITC longitudinal gain K_x', '1/s', 0.0, 50.0),
    P('itc.k_y', 'double', 1.0, 'ITC lateral gain K_y', '1/(m s)', 0.0, 200.0),
    P('itc.theta_init', 'double_array', [1.0, 0.0, 1.0, 0.0], 'MRAC theta(0) with ITC: '
      'theta_v1, theta_v2, theta_w1, theta_w2', '', -10.0, 50.0, length=4),
    P('ktc.k_x', 'double', 1.0, 'Kanayama gain K_x', '1/s', 0.0, 50.0),
    P('ktc.k_y', 'double', 1.0, 'Kanayama gain K_y', '1/m^2', 0.0, 200.0),
    P('ktc.k_theta', 'double', 1.0, 'Kanayama gain K_theta', '1/m', 0.0, 200.0),
    P('ktc.theta_init', 'double_array', [1.0, 1.0, 1.0, 1.0], 'MRAC theta(0) with KTC: '
      'theta_v1, theta_v2, theta_w1, theta_w2', '', -10.0, 50.0, length=4),
    P('bias.v_b_mps', 'double', 0.0, 'Known linear bias velocity mean subtracted by ITC',
      'm/s', -0.5, 0.5),
    P('bias.omega_b_radps', 'double', 0.1, 'Known angular bias velocity mean subtracted by '
      'ITC', 'rad/s', -1.0, 1.0),
    P('bias_estimator.enabled', 'bool', False, 'Estimate the bias velocities online (ITC)'),
    P('bias_estimator.gamma_v', 'double', 0.5, 'Linear bias adaptation rate', '1/s^2', 0.0,
      20.0),
    P('bias_estimator.gamma_omega', 'double', 0.5, 'Angular bias adaptation rate',
      '1/(m s^2)', 0.0, 20.0),
    P('bias_estimator.max_v_mps', 'double', 0.2, 'Bound of the linear bias estimate', 'm/s',
      0.0, 0.5),
    P('bias_estimator.max_omega_radps', 'double', 0.5, 'Bound of the angular bias estimate',
      'rad/s', 0.0, 1.0),
    P('bias_estimator.max_error_m', 'double', 0.1, 'After a (re)start the estimator learns an '
      "axis once the tracked point's error on it (x_e, y_e) has come within this, then "
      'whatever the error: the catch-up of a resume behind the reference, learnt as a bias, '
      'wound the estimate up to its bound and sped the chair 0.2 m/s past its reference', 'm',
      0.01, 1.0),
    P('mrac.mode', 'string', 'paper', "Adaptation law: the paper's, or normalised with "
      'projection and leakage', choices=('paper', 'robust')),
    P('mrac.linear.lambda', 'double', 1.0, 'Linear reference-model bandwidth lambda_v', '1/s',
      0.01, 50.0),
    P('mrac.linear.gamma', 'double', 1.0, 'Linear adaptation rate gamma_v', '', 0.0, 100.0),
    P('mrac.angular.lambda', 'double', 1.0, 'Angular reference-model bandwidth lambda_w',
      '1/s', 0.01, 50.0),
    P('mrac.angular.gamma', 'double', 1.0, 'Angular adaptation rate gamma_w', '', 0.0, 100.0),
    P('mrac.theta_min', 'double_array', [0.05, 0.0], 'Robust mode: lower bounds of theta1, '
      'theta2', '', -10.0, 50.0, length=2),
    P('mrac.theta_max', 'double_array', [10.0, 20.0], 'Robust mode: upper bounds of theta1, '
      'theta2', '', -10.0, 50.0, length=2),
    P('mrac.leakage', 'double', 0.0, 'Robust mode: leakage of theta towards theta(0)', '1/s',
      0.0, 10.0),
    P('mrac.linear.drive_tau_s', 'double', 0.0, 'Time constant of the linear drive model '
      'whose predicted lag the velocity feedback leaves out (a Smith predictor of the '
      "set-point the commands integrate into); 0: the paper's feedback on the measured "
      'velocity', 's', 0.0, 2.0),
    P('mrac.angular.drive_tau_s', 'double', 0.0, 'The same for the angular drive model', 's',
      0.0, 2.0),
    P('feedforward.linear.lead_s', 'double', 0.0, 'The linear velocity target adds this times '
      "the reference's acceleration (its velocity this long ahead, for drives that lag); 0: "
      "the paper's target", 's', 0.0, 1.0),
    P('feedforward.angular.lead_s', 'double', 0.0, 'The angular velocity target adds this '
      "times the reference's angular acceleration; 0: the paper's target", 's', 0.0, 1.0),
    P('limits.linear.max_velocity', 'double', 1.5, 'Largest forward velocity', 'm/s', 0.01,
      3.0),
    P('limits.linear.min_velocity', 'double', -0.6, 'Largest reverse velocity (negative)',
      'm/s', -3.0, 0.0),
    P('limits.linear.max_acceleration', 'double', 10.0, 'Largest linear acceleration command',
      'm/s^2', 0.01, 20.0),
    P('limits.linear.max_deceleration', 'double', 10.0, 'Largest linear deceleration command, '
      'also the rate of every braking stop (its floor bounds the stop)', 'm/s^2',
      MIN_BRAKING_DECELERATION, 20.0),
    P('limits.linear.max_jerk', 'double', 0.0, "The bridge's linear jerk limit, which the "
      'predicted velocity of a stop without odometry follows (0: commands act at once; a '
      'prediction that ran ahead of the jerk-limited setpoint faded the stop, 0.52 m against '
      "d_max 0.51 m); chair.launch.py and chair_stack refuse a value that is not the bridge's "
      'limits.linear.x.max_jerk', 'm/s^3', 0.0, 1000.0),
    P('limits.angular.max_velocity', 'double', 1.5, 'Largest angular velocity', 'rad/s', 0.01,
      5.0),
    P('limits.angular.max_acceleration', 'double', 10.0, 'Largest angular acceleration '
      'command, also the angular rate of every braking stop (its floor bounds the stop)',
      'rad/s^2', MIN_BRAKING_ALPHA, 30.0),
    P('limits.angular.max_jerk', 'double', 0.0, "The bridge's angular jerk limit "
      '(limits.angular.z.max_jerk), as limits.linear.max_jerk', 'rad/s^3', 0.0, 1000.0),
    P('reverse.offset_m', 'double', 0.25, 'Distance behind C of the point tracked while '
      'reversing', 'm', 0.01, 2.0, read_only=True),
    P('reverse.hysteresis_mps', 'double', 0.02, 'v_R past which the driving direction '
      'switches', 'm/s', 0.0, 0.5),
    P('input_timeout_s', 'double', 0.5, 'Pose, odometry or reference older than this stops '
      'the chair (cannot be disabled) and is dropped if it arrives so old; its age is the '
      'larger of the node-clock age and the monotonic age since arrival (use_sim_time: the '
      'forward steps of /clock, so a paused lockstep clock ages nothing)', 's', 0.01,
      MAX_INPUT_TIMEOUT_S, read_only=True),
    P('input_max_future_s', 'double', 0.2, 'Pose, odometry or reference stamped more than '
      'this ahead of the node clock is dropped (lockstep: at least one simulation period, '
      'a state can arrive before its /clock)', 's', 0.0, 1.0),
    P('braking_timeout_s', 'double', 5.0, 'Braking commands stop after this long even if the '
      "chair is not seen to stand still (then the bridge's watchdog stops it)", 's', 0.1,
      MAX_BRAKING_TIMEOUT_S),
    P('standstill_velocity', 'double', 0.01, 'Encoder speed under which the chair stands '
      'still', 'm/s', 0.0, 0.5),
    P('hold_at_rest', 'bool', True, 'While the reference stands still (zero velocities and '
      'accelerations) and the chair is at rest, brake what is left of its speed instead of '
      'the control law (no creep towards the last centimetre, no ITC bias compensation at '
      'rest, never back to a reference it passed); not while the law asks for more than '
      'standstill_velocity towards a reference ahead (a chair left short of the end of its '
      "path goes on to it); false: the paper's law throughout"),
    P('max_step_s', 'double', 0.5, 'Largest accepted time between two pose messages; longer '
      'gaps restart the controller', 's', 0.001, 5.0),
    P('resume_position_tolerance_m', 'double', 0.3, 'After a stop, control resumes only when '
      'the pose is within this distance of the reference', 'm', 0.01, 10.0),
    P('max_tracking_error_m', 'double', 0.5, 'While tracking, the pose of C farther than this '
      "from the reference's C point latches a braking stop (a localisation jump, a chair "
      'that cannot follow); ~/enable to resume; above resume_position_tolerance_m', 'm', 0.05,
      10.0),
    P('max_pose_jump_m', 'double', 0.3, 'While tracking, a pose of C farther than this from '
      'where the odometry moved the previous one latches a braking stop (a localisation '
      'jump); ~/enable to resume', 'm', 0.01, 10.0),
    P('max_pose_jump_rad', 'double', 0.5, 'The same for the heading: a pose whose heading is '
      'farther than this from the odometry-moved previous one latches a braking stop', 'rad',
      0.01, 3.15),
    P('odom.max_linear_velocity', 'double', 1.4, 'Odometry faster than this is not what the '
      'wheels can do (wheel speed limit x radius): dropped as absurd, never braked from',
      'm/s', 0.05, 10.0),
    P('odom.max_angular_velocity', 'double', 5.0, 'Odometry turning faster than this is '
      'dropped as absurd (2 x wheel speed limit x radius / wheel separation)', 'rad/s', 0.05,
      20.0),
    P('enabled', 'bool', True, 'Start with control enabled (~/enable switches it)'),
    P('diagnostics_period_s', 'double', 1.0, 'Period of /diagnostics', 's', 0.05, 10.0),
    # node-only parameters (not used by the offline tools)
    P('sync_wait_s', 'double', 0.0, 'Longest node time a pose waits for the reference and '
      'odometry of its own stamp (0: step at once with the latest; lockstep: > 0)', 's', 0.0,
      5.0),
    P('qos_depth', 'int', 10, 'Queue depth of every subscription and publisher', '', 1, 1000,
      read_only=True),
    P('base_frame_id', 'string', 'base_link', 'Frame of accel_cmd and the controller outputs'),
    P('debug_topics_every', 'int', 1, 'Publish ~/velocity_target, ~/tracking_error and '
      '~/adaptation on every Nth tracking or braking step (1: every step; 0: never); '
      'accel_cmd goes out on every step', '', 0, 1000),
    P('realtime.priority', 'int', 0, "SCHED_FIFO priority of the controller executable's "
      "process, every thread (1-98; 0: normal scheduling; the bridge's is higher); without "
      'the right (limits.conf rtprio, systemd LimitRTPRIO) a warning, never a crash; not '
      "applied where the controller shares a process (chair_stack: the bridge's applies)", '',
      0, 98, read_only=True),
))


def _check_controller(values: Mapping[str, Any]) -> None:
    dt = values['control_period_s']
    a = values['geometry.a_m']
    v_max = values['limits.linear.max_velocity']
    if dt * v_max / a > MAX_DT_V_OVER_A:
        raise ConfigError(
            f"parameter 'limits.linear.max_velocity' = {v_max:g} m/s is too fast for "
            f'control_period_s = {dt:g} s and geometry.a_m = {a:g} m: dt v_max / a = '
            f'{dt * v_max / a:.2f} > {MAX_DT_V_OVER_A} (the sampled loop diverges)')
    d = values['reverse.offset_m']
    v_rev = -values['limits.linear.min_velocity']
    if dt * v_rev / d > MAX_DT_V_OVER_A:
        raise ConfigError(
            f"parameter 'limits.linear.min_velocity' = {-v_rev:g} m/s is too fast for "
            f'control_period_s = {dt:g} s and reverse.offset_m = {d:g} m: dt |v_min| / d = '
            f'{dt * v_rev / d:.2f} > {MAX_DT_V_OVER_A}')
    for prefix in ('itc', 'ktc'):
        k_x = values[f'{prefix}.k_x']
        if k_x * dt > MAX_KX_DT:
            raise ConfigError(
                f"parameter '{prefix}.k_x' = {k_x:g} 1/s is past the sampled-loop limit: "
                f'k_x dt = {k_x * dt:.2f} > {MAX_KX_DT}')
    k_y = values['itc.k_y']
    if a * k_y * dt > MAX_A_KY_DT:
        raise ConfigError(
            f"parameter 'itc.k_y' = {k_y:g} is past the sampled-loop limit: a k_y dt = "
            f'{a * k_y * dt:.2f} > {MAX_A_KY_DT}')
    lo, hi = values['mrac.theta_min'], values['mrac.theta_max']
    if not all(low < high for low, high in zip(lo, hi)):
        raise ConfigError("parameter 'mrac.theta_min' must be below 'mrac.theta_max' "
                          'element by element')
    if values['max_tracking_error_m'] <= values['resume_position_tolerance_m']:
        raise ConfigError("parameter 'max_tracking_error_m' "
                          f"({values['max_tracking_error_m']:g} m) must be above "
                          "'resume_position_tolerance_m' "
                          f"({values['resume_position_tolerance_m']:g} m): a resumed chair "
                          'would stop at once')
    if values['itc.k_x'] <= 0.0 or values['itc.k_y'] <= 0.0:
        if values['controller_type'] == 'itc':
            raise ConfigError("parameters 'itc.k_x' and 'itc.k_y' must be > 0 for ITC "
                              '(the Lyapunov proof needs positive gains)')


CONTROLLER = NodeSpec(CONTROLLER.node_name, CONTROLLER.params, (_check_controller,))

TRAJECTORY_TYPES = ('line', 'arc', 'line_then_circle', 'figure_eight', 'waypoints',
                    'reversing', 'calibration_floor', 'calibration_lifted')

TRAJECTORY_PUBLISHER = NodeSpec('trajectory_publisher', _GEOMETRY + (
    P('trajectory.type', 'string', 'line_then_circle', 'Reference trajectory',
      choices=TRAJECTORY_TYPES),
    P('trajectory.speed_mps', 'double', 0.4, 'Reference linear velocity v_R', 'm/s', 0.01,
      2.0),
    P('trajectory.omega_radps', 'double', 0.4, 'Reference angular velocity omega_R (arc, '
      'circle)', 'rad/s', -2.0, 2.0),
    P('trajectory.length_m', 'double', 7.0, 'Length of a line', 'm', 0.1, 1000.0),
    P('trajectory.duration_s', 'double', 20.0, 'Duration of an arc', 's', 0.1, 3600.0),
    P('trajectory.line_s', 'double', 10.0, 'Line duration before the circle', 's', 0.1,
      3600.0),
    P('trajectory.circles', 'double', 1.0, 'Number of turns of the circle', '', 0.01, 100.0),
    P('trajectory.radius_m', 'double', 1.5, 'Radius of the figure-eight loops', 'm', 0.2,
      100.0),
    P('trajectory.ramp_s', 'double', 0.0, 'Time to reach the reference velocity from rest '
      "(0: the paper's start step)", 's', 0.0, 60.0),
    P('trajectory.blend_s', 'double', 1.0, 'Time over which the figure-eight reverses its '
      'turn', 's', 0.1, 60.0),
    P('trajectory.chirp_max_hz', 'double', 0.8, 'Calibration manoeuvre: highest frequency of '
      'its chirps of v and omega (peak accelerations: amplitude x 2 pi f)', 'Hz', 0.2, 3.0),
    P('trajectory.forward_m', 'double', 2.0, 'Reversing: forward leg', 'm', 0.1, 100.0),
    P('trajectory.reverse_m', 'double', 1.5, 'Reversing: backward leg', 'm', 0.1, 100.0),
    P('trajectory.pause_s', 'double', 1.0, 'Reversing: stop between the legs', 's', 0.0,
      60.0),
    P('trajectory.waypoints_x', 'double_array', [0.0, 2.0, 4.0, 6.0], 'Waypoint x '
      'coordinates of the C path', 'm', -1e4, 1e4),
    P('trajectory.waypoints_y', 'double_array', [0.0, 0.5, -0.5, 0.0], 'Waypoint y '
      'coordinates of the C path', 'm', -1e4, 1e4),
    P('trajectory.start_pose', 'double_array', [0.0, 0.0, 0.0], 'Start pose of the reference '
      'C point: x, y, theta', 'm, m, rad', -1e4, 1e4, length=3),
    P('publish_rate_hz', 'double', 10.0, 'Rate of the reference topic', 'Hz', 1.0, 1000.0),
    P('wait_for_start', 'bool', False, 'Wait for ~/start before moving the reference'),
    P('pause.ramp_s', 'double', 2.0, '~/pause: time over which the reference slows to a stop '
      'along the path (and ~/start speeds it up again)', 's', 0.1, 30.0),
    P('frame_id', 'string', 'odom', 'Frame of the reference'),
    # a planned path (nav_msgs/Path on plan, or path.waypoints_file): core.path_reference
    P('path.waypoints_file', 'string', '', 'Waypoints YAML ([x, y] or [x, y, yaw] points of '
      'C) followed instead of trajectory.type (empty: none; a path on plan replaces either)'),
    P('path.speed_mps', 'double', 0.5, 'Largest forward speed along a path', 'm/s', 0.01,
      2.0),
    P('path.reverse_speed_mps', 'double', 0.3, 'Largest reverse speed along a path', 'm/s',
      0.01, 1.0),
    P('path.max_acceleration', 'double', 0.3, 'Largest speed-up along a path', 'm/s^2', 0.01,
      5.0),
    P('path.max_deceleration', 'double', 0.5, 'Largest slow-down along a path (also ~/pause)',
      'm/s^2', 0.01, 5.0),
    P('path.max_angular_velocity', 'double', 0.8, 'Largest |omega| along a path', 'rad/s',
      0.01, 3.0),
    P('path.max_angular_acceleration', 'double', 1.0, 'Largest |omega_dot| along a path',
      'rad/s^2', 0.01, 10.0),
    P('path.max_centripetal_acceleration', 'double', 0.5, 'Largest kappa v^2 along a path',
      'm/s^2', 0.01, 5.0),
    P('path.min_spacing_m', 'double', 0.25, 'Path points closer than this to the previous '
      'kept one are dropped before the spline (never a corner the tolerance needs)', 'm',
      0.01, 5.0),
    P('path.allow_reverse', 'bool', True, "Drive backwards where the path's poses face away "
      'from the direction of travel (off: such paths are refused, and a cusp of a path '
      'without yaws is a corner turned on the spot)'),
    P('path.tolerance_m', 'double', 0.05, "The path's corridor: the reference's C point "
      'stays this close to the polyline; a corner it cannot round within it is a stop and a '
      'turn on the spot', 'm', 0.005, 2.0),
    # node-only parameters
    P('path_resolution_s', 'double', 0.1, 'Time between two poses of reference_path', 's',
      0.001, 10.0),
    P('qos_depth', 'int', 10, 'Queue depth of every publisher', '', 1, 1000, read_only=True),
    P('realtime.priority', 'int', 0, 'SCHED_FIFO priority of the trajectory_publisher '
      "executable's process, every thread (1-98; 0: normal scheduling); without the right a "
      'warning, never a crash; not applied where it shares a process (chair_stack: the '
      "bridge's applies)", '', 0, 98, read_only=True),
))


def _check_trajectory(values: Mapping[str, Any]) -> None:
    if values['trajectory.type'] == 'waypoints':
        if len(values['trajectory.waypoints_x']) != len(values['trajectory.waypoints_y']):
            raise ConfigError("parameters 'trajectory.waypoints_x' and "
                              "'trajectory.waypoints_y' must have the same length")
        if len(values['trajectory.waypoints_x']) < 2:
            raise ConfigError("parameter 'trajectory.waypoints_x' needs at least 2 points")


TRAJECTORY_PUBLISHER = NodeSpec(TRAJECTORY_PUBLISHER.node_name, TRAJECTORY_PUBLISHER.params,
                                (_check_trajectory,))

SIM_PLATFORM = NodeSpec('sim_platform', _GEOMETRY + (
    P('model', 'string', 'paper', "Platform model: the paper's unicycle with bias, the "
      'physical differential drive, or the velocity-level dynamic model (De La Cruz and '
      'Carelli 2008)', choices=('paper', 'physical', 'velocity')),
    P('rate_hz', 'double', 10.0, 'Simulation (and odometry) rate', 'Hz', 1.0, 1000.0),
    P('seed', 'int', 0, 'Seed of every random process', '', 0, 2 ** 31 - 1),
    P('initial_pose', 'double_array', [0.0, 0.0, 0.0], 'Start pose of C: x, y, theta',
      'm, m, rad', -1e4, 1e4, length=3),
    P('lockstep', 'bool', False, 'Advance only when the command for the published state has '
      'arrived (deterministic, with /clock)'),
    P('publish_clock', 'bool', False, 'Publish /clock and run as fast as the loop allows'),
    P('lockstep_timeout_s', 'double', 2.0, 'Wall time to wait for a command in lockstep '
      'before advancing without one (reported)', 's', 0.01, 60.0),
    P('cmd_timeout_s', 'double', 0.5, 'Real time: a command older than this is replaced by '
      'braking', 's', 0.01, 5.0),
    P('duration_s', 'double', 0.0, 'Stop publishing after this much simulated time (0: '
      'run until shut down)', 's', 0.0, 1e6),
    P('wheel_radius_m', 'double', 0.17, 'Nominal drive-wheel radius', 'm', 0.05, 0.5,
      read_only=True),
    P('wheel_separation_m', 'double', 0.56, 'Distance between the drive wheels', 'm', 0.2,
      1.5, read_only=True),
    P('paper.k_v', 'double', 1.0, 'Linear actuator gain k_v (paper model)', '', 0.1, 10.0),
    P('paper.k_w', 'double', 1.0, 'Angular actuator gain k_w (paper model)', '', 0.1, 10.0),
    P('paper.tau_v_s', 'double', 0.0, 'Paper model: first-order lag of a velocity-controlled '
      "linear drive behind its integrated set-point (0: none, the paper's plant)", 's', 0.0,
      2.0),
    P('paper.tau_omega_s', 'double', 0.0, 'Paper model: first-order lag of the angular '
      'velocity behind its set-point (0: none)', 's', 0.0, 2.0),
    P('velocity.theta', 'double_array', [0.2604, 0.2509, -0.000499, 0.9965, 0.00263, 1.0768],
      'Velocity model: theta1 [s], theta2 [s], theta3 [m s/rad^2], theta4, theta5 [s/m], '
      "theta6 of u' = (theta3 w^2 - theta4 u + u_ref)/theta1, w' = (-theta5 u w - theta6 w "
      "+ w_ref)/theta2 (default: De La Cruz and Carelli's Pioneer 3-DX)", '', -10.0, 10.0,
      length=6),
    P('bias.kind', 'string', 'white', 'Bias velocity process',
      choices=('none', 'white', 'held', 'ou', 'constant')),
    P('bias.mean_v_mps', 'double', 0.0, 'Mean linear bias v_b', 'm/s', -0.5, 0.5),
    P('bias.mean_omega_radps', 'double', 0.1, 'Mean angular bias omega_b', 'rad/s', -1.0,
      1.0),
    P('bias.std_v_mps', 'double', 0.1, 'Standard deviation of v_b', 'm/s', 0.0, 1.0),
    P('bias.std_omega_radps', 'double', 0.1, 'Standard deviation of omega_b', 'rad/s', 0.0,
      2.0),
    P('bias.hold_s', 'double', 1.0, 'Held bias: time between draws', 's', 0.001, 100.0),
    P('bias.ou_tau_s', 'double', 2.0, 'Ornstein-Uhlenbeck bias: correlation time', 's',
      0.001, 1000.0),
    P('bias.drift_v_mps_per_s', 'double', 0.0, 'Drift of the mean linear bias over time (0: '
      'steady)', 'm/s^2', -0.05, 0.05),
    P('bias.drift_omega_radps_per_s', 'double', 0.0, 'Drift of the mean angular bias over '
      'time (0: steady)', 'rad/s^2', -0.1, 0.1),
    P('physical.user_mass_kg', 'double', 77.0, 'Mass of the user', 'kg', 0.0, 200.0),
    P('physical.chair_mass_kg', 'double', 60.0, 'Mass of the chair', 'kg', 10.0, 300.0),
    P('physical.inertia_kgm2', 'double', 12.0, 'Yaw inertia about G', 'kg m^2', 0.1, 100.0),
    P('physical.wheel_radius_left_m', 'double', 0.1695, 'True left wheel radius', 'm', 0.05,
      0.5),
    P('physical.wheel_radius_right_m', 'double', 0.1705, 'True right wheel radius', 'm',
      0.05, 0.5),
    P('physical.motor_gain_left', 'double', 0.97, 'Left drive velocity-loop gain', '', 0.1,
      2.0),
    P('physical.motor_gain_right', 'double', 1.03, 'Right drive velocity-loop gain', '', 0.1,
      2.0),
    P('physical.motor_tau_left_s', 'double', 0.15, 'Left drive velocity-loop time constant',
      's', 0.005, 2.0),
    P('physical.motor_tau_right_s', 'double', 0.12, 'Right drive velocity-loop time constant',
      's', 0.005, 2.0),
    P('physical.max_wheel_force_n', 'double', 400.0, 'Largest traction force per wheel', 'N',
      1.0, 5000.0),
    P('physical.viscous_n_per_mps', 'double', 8.0, 'Viscous rolling resistance', 'N s/m',
      0.0, 500.0),
    P('physical.coulomb_n', 'double', 15.0, 'Coulomb rolling resistance', 'N', 0.0, 500.0),
    P('physical.caster_torque_nm', 'double', 6.0, 'Yaw torque of casters set perpendicular '
      'at start', 'N m', 0.0, 200.0),
    P('physical.caster_decay_m', 'double', 0.3, 'Distance over which the casters swivel into '
      'line', 'm', 0.01, 10.0),
    P('physical.encoder_counts_per_rev', 'int', 4096, 'Encoder counts per wheel revolution',
      '', 16, 10 ** 7),
    P('physical.encoder_noise_counts', 'double', 0.5, 'Standard deviation of encoder count '
      'noise', 'counts', 0.0, 100.0),
    P('physical.course', 'string', 'flat', "Ground: flat, or the paper's inclined course "
      '(section 4.2.4)', choices=('flat', 'incline')),
    P('physical.substep_s', 'double', 0.002, 'Integration step of the physical model', 's',
      1e-4, 0.01),
    P('physical.slip_left', 'double', 0.0, 'Slip ratio of the left wheel on the slip stretch '
      '(the wheel turns 1/(1 - s) times faster than the ground under it)', '', 0.0, 0.5),
    P('physical.slip_right', 'double', 0.0, 'Slip ratio of the right wheel on the slip '
      'stretch', '', 0.0, 0.5),
    P('physical.slip_from_m', 'double', 0.0, 'Distance travelled where the slip stretch '
      'starts', 'm', 0.0, 1e6),
    P('physical.slip_to_m', 'double', 1e6, 'Distance travelled where the slip stretch ends',
      'm', 0.0, 1e6),
    P('physical.caster_flutter_nm', 'double', 0.0, 'Standard deviation of a random caster yaw '
      'torque (shimmy on an uneven floor; 0: none)', 'N m', 0.0, 200.0),
    P('physical.caster_flutter_tau_s', 'double', 0.5, 'Correlation time of the caster flutter',
      's', 0.01, 100.0),
    P('physical.inertia_factor', 'double', 1.0, "Factor on the chair's mass and yaw inertia "
      "in its equations of motion that the drives' loops are not tuned for (their gains stay "
      'those of the nominal mass)', '', 0.2, 10.0),
    P('latency.pose_s', 'double', 0.0, 'Age of the pose the controller is given (ground_truth '
      'in the node; 0: the present)', 's', 0.0, 0.5),
    P('latency.odom_s', 'double', 0.0, 'Age of the odometry: encoder velocity, encoder pose, '
      'wheels (0: the present)', 's', 0.0, 0.5),
    # node-only parameters
    P('odom_frame_id', 'string', 'odom', 'Frame of odom and ground_truth'),
    P('base_frame_id', 'string', 'base_link', 'Child frame of odom and ground_truth (C)'),
    P('wheel_joint_names', 'string_array', ['left_wheel_joint', 'right_wheel_joint'],
      'Names of the left and right wheel joints in joint_states', length=2),
    P('lockstep_min_subscribers', 'int', 1, 'Lockstep: subscribers that ground_truth and odom '
      'must have before the first state is published (a recorder counts)', '', 1, 100),
    P('clock_start_s', 'double', 1.0, 'Simulated time of the first state when publishing '
      '/clock (> 0: time 0 means "no clock yet" to ROS)', 's', 0.001, 1e6),
    P('qos_depth', 'int', 10, 'Queue depth of every publisher and subscription', '', 1, 1000,
      read_only=True),
))


def _check_sim_platform(values: Mapping[str, Any]) -> None:
    if values['velocity.theta'][0] <= 0.0 or values['velocity.theta'][1] <= 0.0:
        raise ConfigError("parameter 'velocity.theta': theta1 and theta2 must be > 0")
    if values['physical.slip_from_m'] > values['physical.slip_to_m']:
        raise ConfigError("parameter 'physical.slip_from_m' must not be past "
                          "'physical.slip_to_m'")


SIM_PLATFORM = NodeSpec(SIM_PLATFORM.node_name, SIM_PLATFORM.params, (_check_sim_platform,))

NODE_SPECS = {spec.node_name: spec for spec in (CONTROLLER, TRAJECTORY_PUBLISHER, SIM_PLATFORM)}
