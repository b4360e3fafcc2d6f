rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 17999815784
  starting_time:
    nanoseconds_since_epoch: 1797515711799518381
  message_count: 9599
  topics_with_message_count:
  - topic_metadata:
      name: /ems/route
      type: ems_dp_msgs/msg/RoutePrediction
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 10\n  reliability: 1\n  durability:\
        \ 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1
  - topic_metadata:
      name: /ems/battery_state
      type: sensor_msgs/msg/BatteryState
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1905
  - topic_metadata:
      name: /ems/setpoint
      type: ems_dp_msgs/msg/SetPoint
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1903
  - topic_metadata:
      name: /ems/driver_demand
      type: ems_dp_msgs/msg/DriverDemand
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1904
  - topic_metadata:
      name: /ems/plan
      type: ems_dp_msgs/msg/Plan
      serialization_format: cdr
      offered_qos_profiles: "- history: 1\n  depth: 1\n  reliability: 1\n  durability:\
        \ 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 32
  - topic_metadata:
      name: /ems/powertrain_state
      type: ems_dp_msgs/msg/PowertrainState
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1905
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 1905
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles: "- history: 2\n  depth: 10\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions:\
        \ false\n"
      type_description_hash: ''
    message_count: 44
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - vail_to_golden_1903s_0.mcap
  files:
  - path: vail_to_golden_1903s_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797515711799518381
    duration:
      nanoseconds: 17999815784
    message_count: 9599
  custom_data:
    mcap_compression: zstd
    writer: ems_dp
    messages_lost: '0'
    messages_lost_by_topic: '{"/ems/route": 0, "/ems/battery_state": 0, "/ems/setpoint":
      0, "/ems/driver_demand": 0, "/ems/plan": 0, "/ems/powertrain_state": 0, "/clock":
      0, "/diagnostics": 0}'
    lost_detection: 'True'
  ros_distro: jazzy
