rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 11113059344
  starting_time:
    nanoseconds_since_epoch: 1798214575244114194
  message_count: 2087
  topics_with_message_count:
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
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
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 402
  - topic_metadata:
      name: /finger/tip
      type: geometry_msgs/msg/PointStamped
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
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
    message_count: 401
  - topic_metadata:
      name: /finger/reference
      type: trajectory_msgs/msg/JointTrajectory
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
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
      type_description_hash: RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e
    message_count: 420
  - topic_metadata:
      name: /finger/pressure_cmd
      type: sensor_msgs/msg/FluidPressure
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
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
      type_description_hash: RIHS01_22dfb2b145a0bd5a31a1ac3882a1b32148b51d9b2f3bab250290d66f3595bc32
    message_count: 401
  - topic_metadata:
      name: /finger/mesh
      type: visualization_msgs/msg/Marker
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
      type_description_hash: RIHS01_45b13ccf791f225962bf74e746f9644518855d783a6f42ba0cc14fde2b4f3ce0
    message_count: 41
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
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
      - history: unknown
        depth: 0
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
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 21
  - topic_metadata:
      name: /finger/state
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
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
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 401
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - fmc_ddpg_0.mcap
  files:
  - path: fmc_ddpg_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1798214575244114194
    duration:
      nanoseconds: 11113059344
    message_count: 2087
  custom_data:
    run_name: fmc_ddpg
    namespace: /finger
    nodes: '[{"name": "finger_sim", "package": "finger_sim", "executable": "finger_sim", "parameters": [{"file": "/work/main/.venv/share/finger_bringup/config/finger_sim.yaml", "sha256": "48a2d99b160d4fce506c3ce69b353994086323f68906de952b0b651e04afb2a9", "content": "# The simulator node. Every setting of finger_sim.FingerConfig is a parameter under the same\n# dotted name (solver.dt, limits.p_max, ...); out-of-range values are refused at start-up with\n# the parameter''s name. Units: SI.\n/**/finger_sim:\n  ros__parameters:\n    mode: lockstep            # lockstep | realtime\n    lockstep_timeout: 1.0     # [s wall] before timeout_policy applies\n    timeout_policy: hold      # hold | stop\n    max_steps: 0              # 0: run until stopped\n    mesh_every: 10            # publish the mesh Marker every N steps\n    # the physical finger (docs/simulator.md): quadratic triangles on about 8 000 nodes, wall\n    # contact, SDIRK2 with error-controlled substeps, p_max 10 kPa, run by its shipped reduced model\n    mesh_order: 2\n    mesh_nodes: 8000\n    rom_file: auto            # auto: the shipped reduced model when one fits these settings; \"\": the full model\n    material:\n      law: neo_hookean\n      young: 550000.0\n      poisson: 0.45\n    contact:\n      enabled: true\n    solver:\n      dt: 0.05\n      scheme: sdirk2\n      substeps: 2             # the first period''s substeps with error control; every period''s with tolerance 0\n      tolerance: 0.001        # [rad] > 0: error-controlled substeps (docs/simulator.md, \"Time stepping\"); 0: fixed\n      mode: newton\n    limits:\n      p_max: 10000.0\n"}, {"max_steps": 400}, {"lockstep_timeout": 30.0}, {"start_after_subscribers": 2}], "remappings": {}}, {"name": "reference_publisher", "package": "finger_sim", "executable": "reference_publisher", "parameters": [{"file": "/work/main/.venv/share/finger_bringup/config/reference_publisher.yaml", "sha256": "96301de42e4cba75a46f48b21efb7e9d0e626a16af6ed3f13e86fc85154307c3", "content": "/**/reference_publisher:\n  ros__parameters:\n    use_sim_time: true\n    trajectory: test          # test | a YAML/JSON mapping, e.g. \"{kind: sine, amplitude: 0.3, ...}\" | \"{kind: csv, path: ...}\"\n    preview_steps: 1          # points after the current one (the LSTM needs theta_r(t + dt))\n    dt: 0.05                  # [s], the simulator''s solver.dt\n"}, {"trajectory": "stress"}, {"dt": 0.05, "reachable_min": -0.0, "reachable_max": 1.6794564283178217}], "remappings": {}}, {"name": "fmc_controller", "package": "fmc_controller", "executable": "fmc_controller", "parameters": [{"file": "/work/main/.venv/share/finger_bringup/config/fmc_controller.yaml", "sha256": "4d85aa6b265c9dd4da4f59451371353e7393dee6ddb247e4cf08fe7a94e862d5", "content": "# The finite memory controller node: its weights come from a file (schema fmc_weights/1).\n# Without weights_file it loads the package''s shipped default (see its provenance).\n/**:  # any FMC node, whatever its name\n  ros__parameters:\n    use_sim_time: true\n"}, {"weights_file": "/work/main/runs/ddpg_window/s0/fmc_ddpg/fmc_ddpg.yaml"}, {"simulator_dt": 0.05, "simulator_p_max": 10000.0}], "remappings": {}}]'
    finger_authentication: '{"mode": "authenticated", "side_channel": "/unauthenticated", "signed_topics": ["/diagnostics", "/finger/clock_tag", "/finger/pressure_cmd", "/finger/reference", "/finger/state"], "unauthenticated": {}}'
    finger_writers: '{"/clock": ["/finger/finger_sim", "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"], "/diagnostics": ["/finger/finger_sim", "/finger/fmc_controller", "/finger/reference_publisher", "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"], "/finger/mesh": ["/finger/finger_sim", "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"], "/finger/pressure_cmd": ["/finger/fmc_controller"], "/finger/reference": ["/finger/reference_publisher"], "/finger/state": ["/finger/finger_sim"], "/finger/tip": ["/finger/finger_sim", "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"]}'
  ros_distro: jazzy