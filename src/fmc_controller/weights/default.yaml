schema: fmc_weights/1
memory_units: 4
weights:
- -4.280182361602783
- 1.4509459733963013
- 0.4728391766548157
- -0.2981431782245636
- -0.038045547902584076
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
  training_samples: 20800
  episodes: 52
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
    episode: 52
    env_steps: 20800
    wall_time_s: 1338.41
    mean_episode_reward: -0.7006094427212008
    validation_error_deg: 0.9274477804589691
    validation_excess_deg: 0.6621629890690728
  date: '2026-12-18'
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
    mesh_nodes: 8000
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
  converted: '2026-12-23: bias 0.0008861655951477587 set to 0 (the paper''s FMC has
    none; a bias in an increment law is a constant ramp of the pressure); weights
    as trained'
manifest:
  content: 0806fa07a4d4e71aa6185bb52c10d4f3c7ecedf3be07a1f5384e1809ce8cd5fa
  files: {}
