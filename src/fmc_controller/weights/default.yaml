schema: fmc_weights/1
memory_units: 4
weights:
- -7.926854610443115
- 2.9503490924835205
- 0.51754230260849
- 0.48270079493522644
- 0.366279274225235
bias: -0.004181522876024246
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: FMC-DDPG (stable-baselines3 DDPG, single-layer actor)
  run: fmc_ddpg
  seed: 0
  training_samples: 20400
  episodes: 51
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
    episode: 51
    env_steps: 20400
    wall_time_s: 229.94
    mean_episode_reward: -10.070611462032609
    validation_error_deg: 1.9719353085030882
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
      noise: 0.05
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
