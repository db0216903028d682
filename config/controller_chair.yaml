# Parameters of the controller node on the chair: the paper's experiments (Table 2: a, Kanayama
# gains, lambda = gamma = 1, the biases measured by lifting the chair) with the values that meet
# issue 10's aim across the robustness matrix (wheelchair-sim --matrix; README "On the chair"):
#   ITC K_x = 1, K_y = 3 (Table 2: 0.5, 0.5): 0.5 misses on a 0.4 s drive lag (x) and a slip
#     patch (y); 3 with the drive-lag model below (without it 3 rang on slow drives);
#   theta(0) = (1, 1, 1, 3): velocity feedback from the first step, theta_w2 = 3 in yaw
#     (the paper's theta2(0) = 0 feeds a start lag back only as fast as theta2 adapts);
#   the drive-lag model in the MRAC's velocity feedback (drive_tau_s 0.15 s linear, 0.3 s
#     angular: the drives' 0.12-0.15 s; in yaw the chair's inertia per wheel is about twice the
#     half mass the drives' loops are tuned for) and a 0.2 s feed-forward lead on the
#     reference accelerations: without them the drives' lag, wound up by the velocity
#     feedback, set the figure-eight's 4.6 cm of lateral error (issue 18; README);
#   the online bias estimator on: a per-chair constant or drifting bias is not the lifted mean;
#   mrac.mode robust: normalised, projected adaptation (bounded by construction; the paper's
#     law let theta grow to 3.3 with 50 ms latency on the figure-eight).
# Use: ros2 run wheelchair_control controller --ros-args --params-file config/controller_chair.yaml
controller:
  ros__parameters:
    geometry: {a_m: 0.25}
    controller_type: itc
    control_period_s: 0.1
    itc:
      k_x: 1.0
      k_y: 3.0
      theta_init: [1.0, 1.0, 1.0, 3.0]
    ktc:
      k_x: 1.0
      k_y: 1.0
      k_theta: 1.0
      theta_init: [1.0, 1.0, 1.0, 1.0]
    bias: {v_b_mps: 0.01, omega_b_radps: 0.11}
    bias_estimator: {enabled: true, gamma_v: 0.5, gamma_omega: 0.5, max_v_mps: 0.2,
      max_omega_radps: 0.5, max_error_m: 0.1}
    mrac:
      mode: robust
      linear: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.15}
      angular: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.3}
      theta_min: [0.05, 0.0]
      theta_max: [10.0, 20.0]
      leakage: 0.0
    limits:
      # max_jerk: config/can_bridge.yaml's, which a stop's predicted velocity follows
      linear: {max_velocity: 1.0, min_velocity: -0.5, max_acceleration: 1.5, max_deceleration: 1.5,
               max_jerk: 5.0}
      angular: {max_velocity: 1.2, max_acceleration: 3.0, max_jerk: 20.0}
    feedforward:
      linear: {lead_s: 0.2}
      angular: {lead_s: 0.2}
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
    # the debug topics (~/velocity_target, ~/tracking_error, ~/adaptation) at a tenth of the
    # pose rate: three of its four messages a step (issue 11's CPU budget)
    debug_topics_every: 10
    # SCHED_FIFO for the controller's process (README, On the chair); the bridge's is 80
    realtime: {priority: 70}
