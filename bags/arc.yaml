# Override for the chair_itc_arc sample bag: the paper's arc experiment (section 4.2.3),
# starting at once (the chair files wait for ~/start).
trajectory_publisher:
  ros__parameters:
    wait_for_start: false
    trajectory:
      type: arc
      speed_mps: 0.45
      omega_radps: 0.3
      duration_s: 21.0
