schema: fmc_weights/1
memory_units: 4
weights:
- -12.875539779663086
- 3.73309326171875
- 0.23516274988651276
- 0.032974906265735626
- 1.0124413967132568
bias: -0.002570078242570162
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: FMC-SAC (stable-baselines3 SAC, single-layer actor)
  run: fmc_sac
  seed: 0
  training_samples: 22400
  episodes: 56
  episodes_run: 60
  selection: validation
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  best:
    episode: 56
    env_steps: 22400
    wall_time_s: 356.03
    mean_episode_reward: -0.22797322961705663
    validation_error_deg: 2.1803064566429713
  date: '2026-12-12'
  complete: true
  interrupted: false
  config:
    memory_units: 4
    action_bound: 20000.0
    increments:
    - -8000.0
    - -2000.0
    - -500.0
    - -100.0
    - 0.0
    - 100.0
    - 500.0
    - 2000.0
    - 8000.0
    reward_floor: -1.0
    reward: squared
    mesh_nodes: 500
    sb3:
      learning_rate: 0.003
      gamma: 0.9
      batch_size: 256
      learning_starts: 400
      target_entropy: -3.0
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
        log_std_init: -3.0
