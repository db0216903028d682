# Parameters of the sim_platform node for simulation: the paper's section 4.1 scenario
# (line then circle at 0.4 m/s, a = 0.25 m), equal to the spec defaults.
# Use: ros2 run wheelchair_control sim_platform --ros-args --params-file config/sim_platform.yaml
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
    paper: {k_v: 1.0, k_w: 1.0, tau_v_s: 0.0, tau_omega_s: 0.0}
    velocity: {theta: [0.2604, 0.2509, -0.000499, 0.9965, 0.00263, 1.0768]}
    bias: {kind: white, mean_v_mps: 0.0, mean_omega_radps: 0.1, std_v_mps: 0.1, std_omega_radps: 0.1,
      hold_s: 1.0, ou_tau_s: 2.0, drift_v_mps_per_s: 0.0, drift_omega_radps_per_s: 0.0}
    physical: {user_mass_kg: 77.0, chair_mass_kg: 60.0, inertia_kgm2: 12.0, wheel_radius_left_m: 0.1695,
      wheel_radius_right_m: 0.1705, motor_gain_left: 0.97, motor_gain_right: 1.03,
      motor_tau_left_s: 0.15, motor_tau_right_s: 0.12, max_wheel_force_n: 400.0, viscous_n_per_mps: 8.0,
      coulomb_n: 15.0, caster_torque_nm: 6.0, caster_decay_m: 0.3, encoder_counts_per_rev: 4096,
      encoder_noise_counts: 0.5, course: flat, substep_s: 0.002, slip_left: 0.0, slip_right: 0.0,
      slip_from_m: 0.0, slip_to_m: 1000000.0, caster_flutter_nm: 0.0, caster_flutter_tau_s: 0.5,
      inertia_factor: 1.0}
    latency: {pose_s: 0.0, odom_s: 0.0}
    odom_frame_id: odom
    base_frame_id: base_link
    wheel_joint_names: [left_wheel_joint, right_wheel_joint]
    lockstep_min_subscribers: 1
    clock_start_s: 1.0
    qos_depth: 10
