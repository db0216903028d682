# Parameters of the can_bridge node on the chair: two CiA 402 wheel drives on SocketCAN.
# Use: ros2 run wheelchair_control can_bridge --ros-args --params-file config/can_bridge.yaml
# Bring the link up first: ip link set can0 up type can bitrate 500000
# Geometry and the node ids are read-only: they are hardware identity.
can_bridge:
  ros__parameters:
    # SCHED_FIFO 80 for the SYNC thread, 79 for the bridge's other threads (0: off); needs
    # rtprio (README, On the chair), else a warning. Without it a busy computer stops the chair
    # late (RELIABILITY.md, the deployment's cpu_starvation).
    realtime: {priority: 80, cpu: -1}
    autostart: true
    can:
      interface: socketcan
      channel: can0
      bitrate: 500000
      master_node_id: 127
      sync_rate_hz: 100.0
      heartbeat_period_s: 0.05
    drives:
      left: {node_id: 1, inverted: false}
      # Most chairs mount the right motor mirrored: set true if it counts backwards going forward.
      right: {node_id: 2, inverted: false}
      mode: cyclic_sync_velocity
      # profile_torque is refused unless this is true: in mode 4 a drive that stops by itself
      # only cuts its torque, and the chair coasts (RELIABILITY.md)
      allow_profile_torque: false
      heartbeat_period_ms: 50
      heartbeat_timeout_s: 0.3
      master_heartbeat_timeout_ms: 300
      # the drives stop by themselves 10 SYNC periods after the last setpoint (0x1400:5)
      rpdo_timeout_ms: 100
      profile_acceleration: 15.0
      quick_stop_deceleration: 15.0
      boot_timeout_s: 2.0
      enable_timeout_s: 1.0
    geometry:
      left_wheel_radius: 0.17
      right_wheel_radius: 0.17
      wheel_separation: 0.55
      gear_ratio: 20.0
      encoder_counts_per_rev: 4096
    torque: {mass: 120.0, yaw_inertia: 8.0, motor_rated_torque: 2.0, speed_kp: 15.0,
             speed_ki: 60.0, max_torque: 1000, overspeed_margin: 1.0,
             overspeed_fault_margin: 3.0, overspeed_fault_time_s: 0.5}
    limits:
      linear:
        x: {max_velocity: 1.2, min_velocity: -0.4, max_acceleration: 0.8,
            max_deceleration: 1.5, max_jerk: 5.0}
      angular:
        z: {max_velocity: 1.5, min_velocity: -1.5, max_acceleration: 2.0,
            max_deceleration: 3.0, max_jerk: 20.0}
      wheel: {max_velocity: 8.0}
    cmd_timeout_s: 0.25
    cmd_max_age_s: 0.5
    cmd_max_future_s: 0.05
    accel_cmd: {period_s: 0.1}
    cmd_vel: {enabled: true, stamped: true}  # false: plain Twist (Nav2 Jazzy default)
    # The occupant's joystick (sensor_msgs/Joy on joy, TwistStamped on joystick) always wins:
    # a deflection takes over from autonomy (bridge_state 'manual') until ~/enable, neutral.
    # Its driver must republish faster than cmd_timeout_s (joy_node: autorepeat_rate 20 Hz).
    joystick:
      enabled: true
      axis_linear: 1
      axis_angular: 0
      scale_linear: 1.0
      scale_angular: 1.0
      deadband: 0.1
      max_linear_velocity: 0.6
      max_angular_velocity: 0.8
      # a button that must be held for the stick to drive (sensor_msgs/Joy); -1: none
      deadman_button: -1
    frames: {odom: odom, base: base_link}
    # odom -> base_link on /tf (REP 105); false where an EKF owns that transform
    tf: {publish: true}
    joints: {left: left_wheel_joint, right: right_wheel_joint}
    odom: {wheel_variance_per_m: 0.0001}
    diagnostics_rate_hz: 2.0
    recover: {max_attempts: 3}
