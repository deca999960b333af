schema: fmc_weights/1
memory_units: 4
weights:
- -4.206116199493408
- 0.5959340929985046
- 0.36814287304878235
- -0.3165381848812103
- -0.37690412998199463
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
  training_samples: 2800
  samples_with_validation: 10000
  episodes: 7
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
  validate_after_delay: 4
  best:
    episode: 7
    env_steps: 2800
    samples: 10000
    wall_time_s: 169.44
    mean_episode_reward: -0.6833116251551736
    validation_error_deg: 0.4306559542883968
    validation_excess_deg: 0.45857336506658286
    rms_step_kpa: 0.30366112666280376
  date: '2026-12-25'
  complete: true
  interrupted: false
  config:
    memory_units: 4
    action_bound: 8000.0
    increments:
    - -2560.0
    - -1280.0
    - -640.0
    - -320.0
    - -160.0
    - -80.0
    - -40.0
    - -20.0
    - 0.0
    - 20.0
    - 40.0
    - 80.0
    - 160.0
    - 320.0
    - 640.0
    - 1280.0
    - 2560.0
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
      actor_learning_rate: 2.0e-06
manifest:
  content: 9670757f5fb6781ea03268eb0cca24825772f6918b795d56e5b29ced3046b0bd
  files: {}
