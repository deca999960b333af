# The finger's graph as containers, one node per service, all on one DDS domain.
#
#   docker compose -f docker/compose.yaml up --build --exit-code-from simulator
#       simulator + reference publisher + PI controller + recorder in /finger, 400 lockstep steps
#       of the test trajectory recorded to bags/${RUN_NAME:-compose_pi}; when the simulator ends,
#       compose stops the rest (the recorder closes the bag on SIGTERM)
#   docker compose -f docker/compose.yaml --profile tools run --rm evaluate    # results/<run>/
#   docker compose -f docker/compose.yaml --profile tools run --rm animate     # results/<run>/animation.gif
#   docker compose -f docker/compose.yaml --profile train up trainer
#       two simulators (/finger_0, /finger_1) and the trainer driving both over topics
#
# Variables (from the shell or a .env file beside this one): ROS_DOMAIN_ID (default 0), RUN_NAME
# (the bag's name, default compose_pi: a bag folder that exists and is not empty is refused, so
# give each run its own), STEPS (default 400).
#
# Namespaces: the entrypoint appends `--ros-args -r __ns:=$FINGER_NAMESPACE` to a `ros2 run`
# command when FINGER_NAMESPACE is set, so every service runs the same kind of command and only
# its environment says which finger it belongs to. A third training simulator is one more service
# like finger_1 with FINGER_NAMESPACE: /finger_2, and /finger_2 added to the trainer's
# --namespaces. (`docker compose up --scale` cannot do it: its replicas share one environment,
# hence one namespace, and two simulators in one namespace would answer the same commands.)
#
# DDS: the services share the project's bridge network, where Fast DDS discovers by multicast;
# FASTDDS_BUILTIN_TRANSPORTS=UDPv4 keeps it from trying shared memory between containers, and the
# discovery range must not be LOCALHOST (each container is its own host).
name: soft-finger

x-ros-env: &ros-env
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  FASTDDS_BUILTIN_TRANSPORTS: UDPv4
  PYTHONUNBUFFERED: "1"

x-node: &node
  image: soft-finger:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: *ros-env
  working_dir: /data
  volumes:
    - ../bags:/data/bags
  stop_grace_period: 20s

x-training-simulator: &training-simulator
  <<: *node
  profiles: [train]
  # finger_sim as trainer.topic_backend.SIMULATOR_PARAMETERS has it: no mesh, never stepping alone
  command: [ros2, run, finger_sim, finger_sim, --ros-args,
            --params-file, /ws/install/finger_bringup/share/finger_bringup/config/finger_sim.yaml,
            -p, mesh_every:=0, -p, diagnostics_every:=1000, -p, lockstep_timeout:=3600.0,
            -p, startup_timeout:=3600.0, -p, timeout_policy:=stop]

services:
  simulator:
    <<: *node
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger}
    # starts the loop once the controller and the recorder subscribe to `state`
    command: [ros2, run, finger_sim, finger_sim, --ros-args,
              --params-file, /ws/install/finger_bringup/share/finger_bringup/config/finger_sim.yaml,
              -p, "max_steps:=${STEPS:-400}", -p, start_after_subscribers:=2]

  reference:
    <<: *node
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger}
    command: [ros2, run, finger_sim, reference_publisher, --ros-args,
              --params-file, /ws/install/finger_bringup/share/finger_bringup/config/reference_publisher.yaml]

  controller:
    <<: *node
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger}
    command: [ros2, run, fmc_controller, pi_controller, --ros-args,
              --params-file, /ws/install/finger_bringup/share/finger_bringup/config/pi_controller.yaml]

  recorder:
    <<: *node
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger}
    command: [ros2, run, finger_bringup, recorder, --ros-args,
              -p, "bag:=/data/bags/${RUN_NAME:-compose_pi}", -p, compression:=zstd]

  evaluate:
    <<: *node
    profiles: [tools]
    volumes:
      - ../bags:/data/bags
      - ../results:/data/results
    command: [ros2, run, finger_bringup, finger, evaluate, "/data/bags/${RUN_NAME:-compose_pi}",
              --out, "/data/results/${RUN_NAME:-compose_pi}"]

  animate:
    <<: *node
    profiles: [tools]
    volumes:
      - ../bags:/data/bags
      - ../results:/data/results
    command: [python3, -m, finger_bringup.animate, "/data/bags/${RUN_NAME:-compose_pi}",
              --out, "/data/results/${RUN_NAME:-compose_pi}/animation.gif"]

  finger_0:
    <<: *training-simulator
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger_0}

  finger_1:
    <<: *training-simulator
    environment: {<<: *ros-env, FINGER_NAMESPACE: /finger_1}

  trainer:
    <<: *node
    profiles: [train]
    depends_on: [finger_0, finger_1]
    # it waits a few seconds for the simulators' services; a start that loses that race is retried
    restart: on-failure:3
    volumes:
      - ../bags:/data/bags
      - ../results:/data/results
      - ../runs:/data/runs
    command: [ros2, run, trainer, trainer, fmc, --algorithm, ddpg, --backend, topics,
              --namespaces, /finger_0, /finger_1]
