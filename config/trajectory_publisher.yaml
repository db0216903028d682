# Parameters of the trajectory_publisher node for simulation: the paper's section 4.1 scenario
# (line then circle at 0.4 m/s, a = 0.25 m), equal to the spec defaults.
# Use: ros2 run wheelchair_control trajectory_publisher --ros-args --params-file config/trajectory_publisher.yaml
trajectory_publisher:
  ros__parameters:
    geometry: {a_m: 0.25}
    trajectory:
      type: line_then_circle
      speed_mps: 0.4
      omega_radps: 0.4
      length_m: 7.0
      duration_s: 20.0
      line_s: 10.0
      circles: 1.0
      radius_m: 1.5
      ramp_s: 0.0
      blend_s: 1.0
      forward_m: 2.0
      reverse_m: 1.5
      pause_s: 1.0
      chirp_max_hz: 0.8
      waypoints_x: [0.0, 2.0, 4.0, 6.0]
      waypoints_y: [0.0, 0.5, -0.5, 0.0]
      start_pose: [0.0, 0.0, 0.0]
    publish_rate_hz: 10.0
    wait_for_start: false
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
    realtime: {priority: 0}
