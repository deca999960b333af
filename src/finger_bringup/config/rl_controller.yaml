# One of the paper's plain RL controllers (an rl_policy/1 folder written by `trainer baseline`).
# Without policy it loads the trainer package's shipped DDPG baseline (see its policy.json provenance).
/**:  # any RL controller node, whatever its name
  ros__parameters:
    use_sim_time: true
