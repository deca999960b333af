"""The closed loop's exact gradient (trainer.adjoint) against central differences of its cost, and
what one cost and gradient takes, on the default plant (or the linear toy).

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/bench_adjoint.py [--plant physical|linear] \
        [--steps 30] [--taps all|0]
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from finger_sim import FingerSim  # noqa: E402
from finger_sim.reference import random_training  # noqa: E402
from trainer.adjoint import loop_cost_and_gradient  # noqa: E402
from trainer.rl import REFERENCE_PI, Settings  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="physical", choices=("physical", "linear"))
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--taps", default="all", help="'all' or one tap's index to difference")
    args = ap.parse_args()
    sim = FingerSim(Settings(plant=args.plant, actor_init="zero").config())
    dt = sim.model.config.solver.dt
    kp, ki = REFERENCE_PI[args.plant]
    kp /= 2  # a calm PI, with memory taps, so that every tap matters
    w = np.array([-(kp + ki * dt), kp, 0.05 * kp, -0.025 * kp, 0.01 * kp]) / 8000.0
    reference = random_training(1000, duration=20.0)
    print(f"{platform.machine()}, {os.cpu_count()} cores; plant {args.plant}; {args.steps} steps from rest on "
          f"random_training(1000), ramped in", flush=True)
    t0 = time.perf_counter()
    g = loop_cost_and_gradient(sim, w, 8000.0, reference, args.steps, settle=5)
    print(f"one cost and gradient: {time.perf_counter() - t0:.2f} s (cost {g.cost:.6g})", flush=True)
    taps = range(len(w)) if args.taps == "all" else [int(args.taps)]
    for j in taps:
        h = 1e-5 * abs(w[j])
        up, down = w.copy(), w.copy()
        up[j] += h
        down[j] -= h
        fd = (loop_cost_and_gradient(sim, up, 8000.0, reference, args.steps, settle=5).cost
              - loop_cost_and_gradient(sim, down, 8000.0, reference, args.steps, settle=5).cost) / (2 * h)
        print(f"tap {j}: adjoint {g.gradient[j]:+.6e}, central difference {fd:+.6e}, relative "
              f"{abs(g.gradient[j] - fd) / abs(fd):.1e}", flush=True)


if __name__ == "__main__":
    main()
