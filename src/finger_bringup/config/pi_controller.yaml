# Incremental PI (an FMC with two taps), written by `trainer pi` on 2026-12-24:
# grid search of 36 (kp, ki) pairs, in-process closed loop, 400 steps on
# random_training(seed) for seeds 1000, 1001, 1002, 1003, 1004, 1005 (never the test trajectory):
# best kp = 2000 Pa/rad, ki = 640000 Pa/(rad s), 0.4877 deg of error
# in excess of the feasibility oracle's there (geometric mean over the references).
/**:
  ros__parameters:
    use_sim_time: true
    kp: 2000.0
    ki: 640000.0
    dt: 0.05
    p_max: 10000.0
