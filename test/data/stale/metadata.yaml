rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 10372166552
  starting_time:
    nanoseconds_since_epoch: 1797367624367909742
  message_count: 135
  topics_with_message_count:
  - topic_metadata:
      name: /hand/index/force
      type: geometry_msgs/msg/WrenchStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: best_effort
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
    message_count: 42
  - topic_metadata:
      name: /hand/index/voltage_squared
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 45
  - topic_metadata:
      name: /hand/index/applied_voltage_squared
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 46
  - topic_metadata:
      name: /parameter_events
      type: rcl_interfaces/msg/ParameterEvent
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204
    message_count: 1
  - topic_metadata:
      name: /hand/index/force_setpoint
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - stale_0.mcap
  files:
  - path: stale_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797367624367909742
    duration:
      nanoseconds: 10372166552
    message_count: 135
  custom_data:
    tcp_muscle_control.parameters: "/hand/index/force_controller:\n  ros__parameters:\n    anti_windup: none\n    controller: pi\n    finger: index\n    fp:\n      kf: 43.0\n      kp: 300.0\n    max_force_n: 0.2\n    open_loop:\n      gain_v2_per_n: 42.592\n    output_limit_v: 12.0\n    p:\n      kp: 300.0\n    pi:\n      ki: 70.0\n      kp: 300.0\n    sample_period_s: 0.2\n    stale_timeout_periods: 5\n    start_type_description_service: true\n    tracking_time_s: 1.0\n    tsk:\n      ki: 65.0\n      kp: 360.0\n      m_nb_n: -0.1\n      m_pb_n: 0.03\n      sigma_nb_n: 0.01\n      sigma_pb_n: 0.002\n      sigma_s_n: 0.017\n      v_max_v: 5.0\n    use_sim_time: false\n"
  ros_distro: jazzy
