rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 9998000000
  files:
  - duration:
      nanoseconds: 9998000000
    message_count: 38344
    path: mixed_rosbag2.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 38344
  relative_file_paths:
  - mixed_rosbag2.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 5000
    topic_metadata:
      name: /robot_1/state/ground_truth
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/RobotState
      type_description_hash: 
        RIHS01_357fe057d0e1518b96dd12482ad262a3d94ae0383affd1e87fe7c3f6e8e53a6a
  - message_count: 5000
    topic_metadata:
      name: /robot_1/control/joint_command
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/LegCommandArray
      type_description_hash: 
        RIHS01_8f70565d793a07553e4a8c8d144cab9541669cbdf880a9f0e5888181c701d9e0
  - message_count: 5000
    topic_metadata:
      name: /robot_1/control/grfs
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/GRFArray
      type_description_hash: 
        RIHS01_34c376d2b6ddfc9ee40f76aed35a29ff7a881034871cdc8d476f6129456a647a
  - message_count: 3333
    topic_metadata:
      name: /robot_1/local_plan
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/RobotPlan
      type_description_hash: 
        RIHS01_ea691330270b5643ddfa60e6b26d549665c6258ae8e63af616bf145acf948e22
  - message_count: 2500
    topic_metadata:
      name: /robot_1/body_force/joint_torques
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/BodyForceEstimate
      type_description_hash: 
        RIHS01_ea66e8f0ef271ebe09c8bf4d5c61b974707c06d3a33a024195eb86d6df2db349
  - message_count: 10
    topic_metadata:
      name: /robot_1/control/mode
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/UInt8
      type_description_hash: 
        RIHS01_6138bd83d8c3569cb80a667db03cfc1629f529fee79d944c39c34e352e72f010
  - message_count: 5000
    topic_metadata:
      name: /robot_1/ground_truth/obstacle_joint_torques
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 5000
    topic_metadata:
      name: /robot_1/ground_truth/obstacle_contact
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/GRFArray
      type_description_hash: 
        RIHS01_34c376d2b6ddfc9ee40f76aed35a29ff7a881034871cdc8d476f6129456a647a
  - message_count: 5000
    topic_metadata:
      name: /robot_1/ground_truth/ground_joint_torques
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1
    topic_metadata:
      name: /robot_1/ground_truth/params
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 2500
    topic_metadata:
      name: /robot_1/body_force/toe_forces
      offered_qos_profiles: []
      serialization_format: cdr
      type: quad_msgs/msg/GRFArray
      type_description_hash: 
        RIHS01_34c376d2b6ddfc9ee40f76aed35a29ff7a881034871cdc8d476f6129456a647a
  version: 9
