schema: fmc_weights/1
memory_units: 4
weights:
- - 1.6999999284744263
  - -0.10000000149011612
  - -0.0
  - -0.0
  - -0.0
- - 0.637499988079071
  - -0.03750000149011612
  - -0.0
  - -0.0
  - -0.0
- - 0.21249999105930328
  - -0.012500000186264515
  - -0.0
  - -0.0
  - -0.0
- - 0.0637499988079071
  - -0.0037499999161809683
  - -0.0
  - -0.0
  - -0.0
- - 0.021250000223517418
  - -0.0012499999720603228
  - -0.0
  - -0.0
  - -0.0
- - -0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
- - -0.021250000223517418
  - 0.0012499999720603228
  - 0.0
  - 0.0
  - 0.0
- - -0.0637499988079071
  - 0.0037499999161809683
  - 0.0
  - 0.0
  - 0.0
- - -0.21249999105930328
  - 0.012500000186264515
  - 0.0
  - 0.0
  - 0.0
- - -0.637499988079071
  - 0.03750000149011612
  - 0.0
  - 0.0
  - 0.0
- - -1.6999999284744263
  - 0.10000000149011612
  - 0.0
  - 0.0
  - 0.0
bias:
- -0.08000000566244125
- -0.011250000447034836
- -0.0012500000884756446
- -0.00011249999806750566
- -1.249999968422344e-05
- -0.0
- -1.249999968422344e-05
- -0.00011249999806750566
- -0.0012500000884756446
- -0.011250000447034836
- -0.08000000566244125
activation: argmax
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
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: FMC-DQN (stable-baselines3 DQN, single-layer actor)
  run: fmc_dqn
  seed: 0
  training_samples: 0
  samples_with_validation: 2400
  episodes: 0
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
    episode: 0
    env_steps: 0
    samples: 2400
    wall_time_s: 158.04
    mean_episode_reward: null
    validation_error_deg: 0.6420543516783671
    validation_excess_deg: 0.6857197425336872
    rms_step_kpa: 0.45233999763946253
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
      exploration_fraction: 0.3
      exploration_final_eps: 0.02
      target_update_interval: 400
      policy_kwargs:
        net_arch: []
      learning_rate: 0.001
      learning_starts: 256
      train_freq: 1
      gradient_steps: 4
      exploration_initial_eps: 1.0
manifest:
  content: 2a346b3102ae5ec497b199f763abdf277893bb04948fb6970f919be79be441a5
  files: {}
