# A simulated chair whose parameters the calibration tools are not told: it only generates the
# recording of the calibration path's test (test/test_calibration_path.py) and README's example.
# Heavier user, unmatched drives with slower loops, other radii, resistance and bias than the
# defaults of the physical model.
sim_platform:
  ros__parameters:
    model: physical
    seed: 3
    bias: {kind: white, mean_v_mps: 0.025, mean_omega_radps: -0.06, std_v_mps: 0.005,
      std_omega_radps: 0.01}
    physical: {user_mass_kg: 105.0, chair_mass_kg: 70.0, inertia_kgm2: 16.0,
      wheel_radius_left_m: 0.1688, wheel_radius_right_m: 0.1714, motor_gain_left: 1.12,
      motor_gain_right: 0.91, motor_tau_left_s: 0.24, motor_tau_right_s: 0.19,
      max_wheel_force_n: 450.0, viscous_n_per_mps: 12.0, coulomb_n: 20.0, caster_torque_nm: 8.0,
      caster_decay_m: 0.3, encoder_counts_per_rev: 4096, encoder_noise_counts: 0.5}
