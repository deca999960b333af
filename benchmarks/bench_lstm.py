"""Per-step inference time of LstmController.act with the shipped default model, both modes.

    PYTHONPATH=src/lstm_controller:src/finger_sim:src/finger_bringup .venv/bin/python benchmarks/bench_lstm.py [--steps 5000] [--model DIR]

One torch thread (as the node runs it). Each step is timed alone with perf_counter_ns around act()
(the state carried, a slow sine as measurement and reference, no simulator in the loop); after 200
warm-up steps. Prints median, p99 and max in microseconds. A measurement, not a test.
"""
import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lstm_controller import load_controller

DEFAULT = Path(__file__).resolve().parents[1] / "src" / "lstm_controller" / "models" / "default"


def bench(controller, steps: int, warmup: int = 200) -> np.ndarray:
    state = controller.initial_state()
    times = np.empty(steps)
    dt = 0.05
    for k in range(-warmup, steps):
        t = k * dt
        ref = [0.6 + 0.2 * math.sin(0.2 * math.pi * t), 0.6 + 0.2 * math.sin(0.2 * math.pi * (t + dt))]
        theta = ref[0] + 0.001 * math.sin(7.0 * t)
        t0 = time.perf_counter_ns()
        _, state = controller.act(state, theta, ref)
        t1 = time.perf_counter_ns()
        if k >= 0:
            times[k] = (t1 - t0) * 1e-3
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--model", default=str(DEFAULT))
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread, python {platform.python_version()}, "
          f"{platform.machine()}; model {a.model}; {a.steps} steps after 200 warm-up")
    print("| mode | median [us] | p99 [us] | max [us] |\n|---|---:|---:|---:|")
    for mode in ("open_loop", "closed_loop"):
        c = load_controller(a.model, mode)
        t = bench(c, a.steps)
        print(f"| {mode} | {np.median(t):.1f} | {np.percentile(t, 99):.1f} | {t.max():.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
