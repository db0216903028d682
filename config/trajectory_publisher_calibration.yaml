# Parameters of the trajectory_publisher node for calibrating a chair on the floor: steps and
# chirps of v and omega (core/calibration_trajectory.py), forward only, about 8 m x 2 m of clear
# floor, 87 s, in two halves around a rest at 43.5 s (fit the first, hold out the second).
# Peak reference accelerations 0.37 m/s^2 and 1.51 rad/s^2: inside config/can_bridge.yaml's
# limits (0.8 m/s^2, 2.0 rad/s^2) and config/controller_chair.yaml's (1.5, 3.0).
# Use: ros2 run wheelchair_control trajectory_publisher --ros-args \
#        --params-file config/trajectory_publisher_calibration.yaml
# Wheels lifted (chair on blocks): trajectory.type calibration_lifted, and the controller's
# pose remapped to the encoder odometry (-r pose:=odom).
trajectory_publisher:
  ros__parameters:
    geometry: {a_m: 0.25}
    trajectory:
      type: calibration_floor
      speed_mps: 0.45
      omega_radps: 0.3
      ramp_s: 1.0
      chirp_max_hz: 0.8
      start_pose: [0.0, 0.0, 0.0]
    publish_rate_hz: 10.0
    wait_for_start: true
    pause: {ramp_s: 2.0}
    frame_id: odom
