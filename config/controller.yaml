# Parameters of the controller node for simulation: the paper's section 4.1 scenario
# (line then circle at 0.4 m/s, a = 0.25 m), equal to the spec defaults.
# Use: ros2 run wheelchair_control controller --ros-args --params-file config/controller.yaml
controller:
  ros__parameters:
    geometry: {a_m: 0.25}
    controller_type: itc
    control_period_s: 0.1
    itc:
      k_x: 1.0
      k_y: 1.0
      theta_init: [1.0, 0.0, 1.0, 0.0]
    ktc:
      k_x: 1.0
      k_y: 1.0
      k_theta: 1.0
      theta_init: [1.0, 1.0, 1.0, 1.0]
    bias: {v_b_mps: 0.0, omega_b_radps: 0.1}
    bias_estimator: {enabled: false, gamma_v: 0.5, gamma_omega: 0.5, max_v_mps: 0.2,
      max_omega_radps: 0.5, max_error_m: 0.1}
    mrac:
      mode: paper
      linear: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.0}
      angular: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.0}
      theta_min: [0.05, 0.0]
      theta_max: [10.0, 20.0]
      leakage: 0.0
    limits:
      linear: {max_velocity: 1.5, min_velocity: -0.6, max_acceleration: 10.0, max_deceleration: 10.0,
               max_jerk: 0.0}
      angular: {max_velocity: 1.5, max_acceleration: 10.0, max_jerk: 0.0}
    feedforward:
      linear: {lead_s: 0.0}
      angular: {lead_s: 0.0}
    reverse: {offset_m: 0.25, hysteresis_mps: 0.02}
    input_timeout_s: 0.5
    input_max_future_s: 0.2
    braking_timeout_s: 5.0
    standstill_velocity: 0.01
    # zero, not the law, while the reference stands still and the chair is at rest
    hold_at_rest: true
    max_step_s: 0.5
    resume_position_tolerance_m: 0.3
    # a localisation jump or a chair that cannot follow latches a braking stop (issue 15)
    max_tracking_error_m: 0.5
    max_pose_jump_m: 0.3
    max_pose_jump_rad: 0.5
    # odometry beyond what the wheels can do (8 rad/s x 0.17 m) is dropped, never braked from
    odom: {max_linear_velocity: 1.4, max_angular_velocity: 5.0}
    enabled: true
    diagnostics_period_s: 1.0
    sync_wait_s: 0.0
    qos_depth: 10
    base_frame_id: base_link
    debug_topics_every: 1
    realtime: {priority: 0}
