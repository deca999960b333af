# Incremental PI (an FMC with two taps). Gains from a documented grid search, not hand-picked:
#   PYTHONPATH=src/finger_sim:src/fmc_controller .venv/bin/python scripts/tune_pi.py
# 25 (kp, ki) pairs, in-process closed loop, 400 steps on random_training(seed) for seeds 0..3
# (never the test trajectory): best kp = 1e4, ki = 3.2e6 with 1.305 deg mean |e| there
# (0.702 deg on the test trajectory). The trainer's tuner will replace these.
/**:  # any PI node, whatever its name (the remapping tests run two)
  ros__parameters:
    use_sim_time: true
    kp: 10000.0   # [Pa/rad]
    ki: 3200000.0   # [Pa/(rad s)]
    dt: 0.05      # [s], the simulator's solver.dt
    p_max: 25000.0  # [Pa], the simulator's limits.p_max
