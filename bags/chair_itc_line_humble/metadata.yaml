rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  duration:
    nanoseconds: 15900006000
  files:
  - duration:
      nanoseconds: 15900006000
    message_count: 1120
    path: chair_itc_line_humble.db3
    starting_time:
      nanoseconds_since_epoch: 1000000000
  message_count: 1120
  relative_file_paths:
  - chair_itc_line_humble.db3
  starting_time:
    nanoseconds_since_epoch: 1000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 160
    topic_metadata:
      name: /reference
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 160
    topic_metadata:
      name: /odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 160
    topic_metadata:
      name: /ground_truth
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
  - message_count: 160
    topic_metadata:
      name: /accel_cmd
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/AccelStamped
  - message_count: 160
    topic_metadata:
      name: /controller/velocity_target
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
  - message_count: 160
    topic_metadata:
      name: /controller/tracking_error
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
  - message_count: 160
    topic_metadata:
      name: /controller/adaptation
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
  version: 5
