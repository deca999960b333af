"""Grid search of the incremental PI's gains on the training family (never the test trajectory).

    PYTHONPATH=src/finger_sim:src/fmc_controller .venv/bin/python scripts/tune_pi.py

The closed loop runs in process (simulator core, no DDS), 400 steps per trajectory, on
``random_training(seed)`` for seeds 0..3; the score is the mean |theta - theta_r| in degrees
(the paper's average tracking error). The trainer will replace this with its own tuner.
"""
import itertools
import sys
import time

import numpy as np

from finger_sim import FingerConfig, FingerSim
from finger_sim.reference import random_training, test_trajectory
from fmc_controller import pi_controller

KP = [1e4, 2e4, 4e4, 8e4, 1.6e5]
KI = [4e5, 8e5, 1.6e6, 3.2e6, 6.4e6]


def mean_abs_error_deg(sim, kp, ki, trajectory, steps=400):
    sim.reset()
    controller = pi_controller(kp, ki, sim.model.config.solver.dt, sim.model.config.limits.p_max)
    memory, theta, errors = controller.initial_state(), 0.0, []
    for k in range(steps):
        ref = trajectory(k * sim.model.config.solver.dt)
        errors.append(abs(theta - ref))
        u, memory = controller.step(memory, theta, ref)
        theta = sim.step(u).observation.tip_angle
    return float(np.degrees(np.mean(errors)))


def main():
    sim = FingerSim(FingerConfig())
    family = [random_training(seed) for seed in range(4)]
    t0 = time.perf_counter()
    print("| kp [Pa/rad] | ki [Pa/(rad s)] | mean |e| on the training family [deg] |\n|---:|---:|---:|")
    best = None
    for kp, ki in itertools.product(KP, KI):
        score = float(np.mean([mean_abs_error_deg(sim, kp, ki, tr) for tr in family]))
        print(f"| {kp:g} | {ki:g} | {score:.4f} |", flush=True)
        if best is None or score < best[0]:
            best = (score, kp, ki)
    score, kp, ki = best
    print(f"\nbest: kp = {kp:g} Pa/rad, ki = {ki:g} Pa/(rad s): {score:.4f} deg on the training family; "
          f"{mean_abs_error_deg(sim, kp, ki, test_trajectory()):.4f} deg on the test trajectory; "
          f"search took {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
