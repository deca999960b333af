# Incremental PI (an FMC with two taps), written by `trainer pi` on 2026-12-12:
# grid search of 30 (kp, ki) pairs, in-process closed loop, 400 steps on
# random_training(seed) for seeds 0, 1, 2, 3 (never the test trajectory):
# best kp = 10000 Pa/rad, ki = 3.2e+06 Pa/(rad s), 1.3052 deg mean |e| there.
/**:
  ros__parameters:
    use_sim_time: true
    kp: 10000.0
    ki: 3200000.0
    dt: 0.05
    p_max: 25000.0
