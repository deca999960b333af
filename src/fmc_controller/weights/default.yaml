schema: fmc_weights/1
memory_units: 4
weights:
- -9.917017936706543
- 2.901668071746826
- 0.507586658000946
- 0.8173068165779114
- 0.623843789100647
bias: 0.00864388421177864
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: FMC-DDPG (stable-baselines3 DDPG, single-layer actor)
  run: job
  seed: 0
  training_samples: 12800
  episodes: 32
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
    episode: 32
    env_steps: 12800
    wall_time_s: 120.96
    mean_episode_reward: -7.48681723415438
    validation_error_deg: 1.9726958833157309
    validation_excess_deg: 0.5967710970812699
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
      noise: 0.05
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
