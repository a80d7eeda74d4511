rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 39900000000
  files:
  - duration:
      nanoseconds: 39900000000
    message_count: 443
    path: walk.db3
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 443
  relative_file_paths:
  - walk.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 400
    topic_metadata:
      name: /people
      offered_qos_profiles: []
      serialization_format: cdr
      type: people_msgs/msg/People
      type_description_hash: 
        RIHS01_9ea98a5e58f833a9532957bca23a6b8006a12885d5a16c8ca41dd901d10c33b6
  - message_count: 3
    topic_metadata:
      name: /jaxplace/events
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 40
    topic_metadata:
      name: /amcl_pose
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PoseWithCovarianceStamped
      type_description_hash: 
        RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e
  version: 9
