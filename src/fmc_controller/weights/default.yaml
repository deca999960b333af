schema: fmc_weights/1
memory_units: 4
weights:
- -4.25
- 0.25
- 0.0
- 0.0
- 0.0
bias: 0.0
activation: tanh
scale: 8000.0
offset: 0.0
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: FMC-DDPG (stable-baselines3 DDPG, single-layer actor)
  run: job
  seed: 0
  training_samples: 400
  samples_with_validation: 2800
  episodes: 1
  episodes_run: 60
  selection: validation
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  validate_every: 4
  best:
    episode: 1
    env_steps: 400
    samples: 2800
    wall_time_s: 48.31
    mean_episode_reward: -0.6003329553606169
    validation_error_deg: 0.459740123660485
    validation_excess_deg: 0.4910378493507848
    rms_step_kpa: 0.33213589443716385
  date: '2026-12-24'
  complete: true
  interrupted: false
  config:
    memory_units: 4
    action_bound: 8000.0
    increments:
    - -3200.0
    - -1200.0
    - -400.0
    - -120.0
    - -40.0
    - 0.0
    - 40.0
    - 120.0
    - 400.0
    - 1200.0
    - 3200.0
    reward_floor: -1.0
    reward: squared
    actor_init: pi
    initial_gains:
    - 2000.0
    - 640000.0
    critic_inputs: context
    reward_normalisation: true
    warmup: actor
    actor_delay: 2000
    mesh_nodes: 8000
    plant: physical
    sb3:
      gamma: 0.9
      batch_size: 256
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
      learning_rate: 0.001
      learning_starts: 256
      train_freq: 1
      gradient_steps: 4
      noise: 0.05
      actor_learning_rate: 1.0e-05
manifest:
  content: b3f4c938e3000496ab13aaefb8d181d7c66111bdc736b093f46a71cd6d25207e
  files: {}
