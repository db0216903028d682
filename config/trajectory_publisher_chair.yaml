# Parameters of the trajectory_publisher node on the chair: the paper's experiments (Table 2).
# Use: ros2 run wheelchair_control trajectory_publisher --ros-args --params-file config/trajectory_publisher_chair.yaml
trajectory_publisher:
  ros__parameters:
    geometry: {a_m: 0.25}
    trajectory:
      type: line
      speed_mps: 0.45
      omega_radps: 0.3
      length_m: 7.0
      duration_s: 21.0
      line_s: 10.0
      circles: 1.0
      radius_m: 1.5
      ramp_s: 1.0
      blend_s: 1.0
      forward_m: 2.0
      reverse_m: 1.5
      pause_s: 1.0
      chirp_max_hz: 0.8
      waypoints_x: [0.0, 2.0, 4.0, 6.0]
      waypoints_y: [0.0, 0.5, -0.5, 0.0]
      start_pose: [0.0, 0.0, 0.0]
    publish_rate_hz: 10.0
    wait_for_start: true
    pause: {ramp_s: 2.0}
    frame_id: odom
    path:
      waypoints_file: ''
      speed_mps: 0.5
      reverse_speed_mps: 0.3
      max_acceleration: 0.3
      max_deceleration: 0.5
      max_angular_velocity: 0.8
      max_angular_acceleration: 1.0
      max_centripetal_acceleration: 0.5
      min_spacing_m: 0.25
      allow_reverse: true
      tolerance_m: 0.05
    path_resolution_s: 0.1
    qos_depth: 10
    # SCHED_FIFO for its process (README, On the chair); the controller's is 70
    realtime: {priority: 60}
