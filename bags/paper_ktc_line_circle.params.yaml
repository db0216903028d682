# Params of the sample bag paper_ktc_line_circle, recorded with wheelchair-bringup sim --record
# (params files: the defaults in config/, --controller ktc).
controller:
  ros__parameters:
    geometry: {a_m: 0.25}
    controller_type: ktc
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
      max_omega_radps: 0.5}
    mrac:
      mode: paper
      # recorded before the drive-lag model and the feed-forward lead (issue 18): off
      linear: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.0}
      angular: {lambda: 1.0, gamma: 1.0, drive_tau_s: 0.0}
      theta_min: [0.05, 0.0]
      theta_max: [10.0, 20.0]
      leakage: 0.0
    limits:
      linear: {max_velocity: 1.5, min_velocity: -0.6, max_acceleration: 10.0, max_deceleration: 10.0}
      angular: {max_velocity: 1.5, max_acceleration: 10.0}
    feedforward:
      linear: {lead_s: 0.0}
      angular: {lead_s: 0.0}
    reverse: {offset_m: 0.25, hysteresis_mps: 0.02}
    input_timeout_s: 0.5
    braking_timeout_s: 5.0
    standstill_velocity: 0.01
    max_step_s: 0.5
    resume_position_tolerance_m: 0.3
    enabled: true
    diagnostics_period_s: 1.0
    sync_wait_s: 0.0
    qos_depth: 10
    base_frame_id: base_link
sim_platform:
  ros__parameters:
    geometry: {a_m: 0.25}
    model: paper
    rate_hz: 10.0
    seed: 0
    initial_pose: [0.0, 0.0, 0.0]
    lockstep: false
    publish_clock: false
    lockstep_timeout_s: 2.0
    cmd_timeout_s: 0.5
    duration_s: 0.0
    wheel_radius_m: 0.17
    wheel_separation_m: 0.56
    paper: {k_v: 1.0, k_w: 1.0}
    bias: {kind: white, mean_v_mps: 0.0, mean_omega_radps: 0.1, std_v_mps: 0.1, std_omega_radps: 0.1,
      hold_s: 1.0, ou_tau_s: 2.0}
    physical: {user_mass_kg: 77.0, chair_mass_kg: 60.0, inertia_kgm2: 12.0, wheel_radius_left_m: 0.1695,
      wheel_radius_right_m: 0.1705, motor_gain_left: 0.97, motor_gain_right: 1.03,
      motor_tau_left_s: 0.15, motor_tau_right_s: 0.12, max_wheel_force_n: 400.0, viscous_n_per_mps: 8.0,
      coulomb_n: 15.0, caster_torque_nm: 6.0, caster_decay_m: 0.3, encoder_counts_per_rev: 4096,
      encoder_noise_counts: 0.5, course: flat, substep_s: 0.002}
    odom_frame_id: odom
    base_frame_id: base_link
    wheel_joint_names: [left_wheel_joint, right_wheel_joint]
    lockstep_min_subscribers: 1
    clock_start_s: 1.0
    qos_depth: 10
