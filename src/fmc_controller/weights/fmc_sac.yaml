schema: fmc_weights/1
memory_units: 4
weights:
- -13.089517593383789
- 3.928622007369995
- -0.21150566637516022
- -0.12450584024190903
- 1.5185786485671997
bias: -0.005190214607864618
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: FMC-SAC (stable-baselines3 SAC, single-layer actor)
  run: job
  seed: 0
  training_samples: 24000
  episodes: 60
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
    episode: 60
    env_steps: 24000
    wall_time_s: 316.85
    mean_episode_reward: -0.3743832742012752
    validation_error_deg: 2.2209823740762125
    validation_excess_deg: 0.7852373528492494
  date: '2026-12-15'
  complete: true
  interrupted: false
  config:
    memory_units: 4
    action_bound: 20000.0
    increments:
    - -8000.0
    - -3000.0
    - -1000.0
    - -300.0
    - -100.0
    - 0.0
    - 100.0
    - 300.0
    - 1000.0
    - 3000.0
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
