schema: fmc_weights/1
memory_units: 4
weights:
- -4.674124717712402
- 0.5685484409332275
- 0.6388603448867798
- -0.062140267342329025
- 0.02008315548300743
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
  training_samples: 17600
  episodes: 44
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
    episode: 44
    env_steps: 17600
    wall_time_s: 795.07
    mean_episode_reward: -0.7284376251625371
    validation_error_deg: 0.8137768035240912
    validation_excess_deg: 0.5358369095435804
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
      target_entropy: -3.0
      policy_kwargs:
        net_arch:
          pi: []
          qf:
          - 64
          - 64
        log_std_init: -3.0
  converted: '2026-12-23: bias 0.0020333381835371256 set to 0 (the paper''s FMC has
    none; a bias in an increment law is a constant ramp of the pressure); weights
    as trained'
manifest:
  content: 7c4ac2bcdf6873e4f4a8139c50dfefa268855e2496deab03601e1225adb62eee
  files: {}
