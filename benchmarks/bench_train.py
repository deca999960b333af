"""Training speed: FMC-DDPG from scratch to its best, where the time goes, and the result against the PI.

    .venv/bin/python benchmarks/bench_train.py [--episodes 60] [--seed 0]

Trains FMC-DDPG in process with the trainer's defaults (``trainer fmc --algorithm ddpg``), then
tracks the default test trajectory in process with the best weights and with the tuned PI
(config/pi_controller.yaml's gains). Prints: wall time, environment steps per second of the whole
training, the split into simulation / SB3 (gradient steps, action selection) / validation, the
wall time from start to the best episode, and both controllers' average error. The environment
steps per second of each backend alone are benchmarks/bench_env.py's.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from finger_sim import FingerConfig
from finger_sim.reference import test_trajectory
from fmc_controller import load_weights, pi_controller
from trainer.direct import shipped_pi_gains
from trainer.objective import errors_deg
from trainer.rl import Settings, train


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        s = train(Settings(kind="fmc", algorithm="ddpg", episodes=a.episodes, seed=a.seed), Path(tmp), "bench",
                  progress=False)
        wall = time.perf_counter() - t0
        fmc, _ = load_weights(s["artifact"])
    cfg = FingerConfig()
    test = [test_trajectory()]
    e_fmc = errors_deg(fmc, test, cfg, steps=401)[0]
    e_pi = errors_deg(pi_controller(*shipped_pi_gains(), cfg.solver.dt, cfg.limits.p_max), test, cfg, steps=401)[0]
    t, best = s["timing"], s["best"]
    print(f"FMC-DDPG, {a.episodes} episodes of 400 steps, seed {a.seed}; {platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load:.2f} at the start\n")
    print("| figure | value |\n|---|---:|")
    rows = [
        ("training wall time [s]", f"{wall:.1f}"),
        ("environment steps / s (whole training)", f"{s['env_steps'] / wall:.0f}"),
        ("simulation [s]", f"{t['simulation_s']:.1f} ({100 * t['simulation_s'] / wall:.0f} %)"),
        ("SB3: gradient steps, actions, buffer [s]", f"{t['sb3_s']:.1f} ({100 * t['sb3_s'] / wall:.0f} %)"),
        ("validation after each episode + export [s]",
         f"{t['validation_and_export_s']:.1f} ({100 * t['validation_and_export_s'] / wall:.0f} %)"),
        ("best episode", f"{best['episode']} ({best['env_steps']} samples)"),
        ("wall time from start to the best FMC [s]", f"{best['wall_time_s']:.1f}"),
        ("best FMC's validation error [deg]", f"{best['validation_error_deg']:.4f}"),
        ("test trajectory, best FMC-DDPG, mean abs error [deg]", f"{e_fmc:.5f}"),
        ("test trajectory, tuned PI, mean abs error [deg]", f"{e_pi:.5f}"),
    ]
    for k, v in rows:
        print(f"| {k} | {v} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
