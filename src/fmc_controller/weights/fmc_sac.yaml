schema: fmc_weights/1
memory_units: 4
weights:
- -4.281940460205078
- 0.36384525895118713
- 0.3722097873687744
- -0.2289855033159256
- -0.275643914937973
bias: 0.0
activation: tanh
scale: 8000.0
offset: 0.0
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: FMC-SAC (stable-baselines3 SAC, single-layer actor)
  run: job
  seed: 0
  training_samples: 14400
  samples_with_validation: 45600
  episodes: 36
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
    episode: 36
    env_steps: 14400
    samples: 45600
    wall_time_s: 561.87
    mean_episode_reward: -0.08250973002348375
    validation_error_deg: 0.4212992301988823
    validation_excess_deg: 0.45027859741581
    rms_step_kpa: 0.31114783095878923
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
      target_entropy: -3.0
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
        log_std_init: -3.0
      learning_rate: 0.001
      learning_starts: 256
      train_freq: 1
      gradient_steps: 4
      actor_learning_rate: 0.0001
manifest:
  content: 6745a50ea61796c00283f8c7fd7cc0a3c612f40868f36b59a86af60a1da41aff
  files: {}
