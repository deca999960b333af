#!/usr/bin/env python3
"""How well can any finite memory controller of the FMC-DDPG's class track, on this simulator?

The FMC-DDPG is selected by its validation error (the geometric mean of the average tracking error
on six training-family references, seeds 1000-1005). This script searches that same objective
directly, without RL: Nelder-Mead over the five weights of the tanh FMC (4 memory units, increments
bounded as in training), started from the tuned PI (which is such an FMC) and from the committed
FMC-DDPG. It also probes the PI's neighbourhood (a derivative term, other gains). Every candidate is
then run once on the test trajectory, which the search never sees.

If the best FMC found this way does not beat the PI on the test trajectory, the RL target "an
FMC-DDPG better than the tuned PI" is not one more hyperparameter away: the PI is already near the
optimum of the controller class on the training family. In process, on the default mesh; an
evaluation is six 400-step runs (5-9 s here), so the default takes 25-35 minutes on a 2-core machine.

    .venv/bin/python scripts/fmc_ceiling.py [--evals 100] [--out results/fmc_ceiling.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import minimize

from finger_sim import FingerConfig, FingerSim
from finger_sim.reference import random_training, test_trajectory
from fmc_controller import FiniteMemoryController, load_weights, pi_controller
from fmc_controller.fmc import pid_controller
from trainer.objective import errors_deg, geometric_mean
from trainer.rl import Settings

ROOT = Path(__file__).resolve().parents[1]
PI_FILE = ROOT / "src/finger_bringup/config/pi_controller.yaml"
FMC_DDPG_FILE = ROOT / "src/fmc_controller/weights/default.yaml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--evals", type=int, default=100, help="Nelder-Mead evaluations per start (default 100)")
    ap.add_argument("--out", type=Path, default=ROOT / "results/fmc_ceiling.json")
    args = ap.parse_args()
    if args.evals < 1:
        ap.error("--evals must be >= 1")

    config = FingerConfig()
    sim = FingerSim(config)
    dt = config.solver.dt
    settings = Settings(kind="fmc", algorithm="ddpg")
    bound, validation = settings.action_bound, [random_training(s, duration=20.0) for s in settings.validation_seeds]
    test = [test_trajectory()]
    gains = yaml.safe_load(PI_FILE.read_text())["/**"]["ros__parameters"]
    kp, ki, p_max = gains["kp"], gains["ki"], gains["p_max"]
    rows: list[dict] = []

    def judge(label: str, controller, evals: int | None = None) -> dict:
        row = dict(controller=label, validation_deg=geometric_mean(errors_deg(controller, validation, config, sim)),
                   test_deg=errors_deg(controller, test, config, sim, steps=401)[0], evaluations=evals)
        rows.append(row)
        print(f"{label:<58} validation {row['validation_deg']:.4f}  test {row['test_deg']:.4f}", flush=True)
        return row

    def tanh_fmc(w_pa_per_rad, bias: float = 0.0) -> FiniteMemoryController:  # weights in Pa/rad, as the PI's
        return FiniteMemoryController(tuple(float(x) / bound for x in w_pa_per_rad), bias, "tanh", bound, p_max)

    pi = pi_controller(kp, ki, dt, p_max)
    judge(f"tuned PI (kp {kp:g}, ki {ki:g}), linear", pi)
    for kd in (-100.0, 100.0, 300.0):
        judge(f"PID kp {kp:g}, ki {ki:g}, kd {kd:g}", pid_controller(kp, ki, kd, dt, p_max))
    for kp2, ki2 in ((3 * kp, ki), (kp, 1.25 * ki), (kp, 0.8 * ki)):
        judge(f"PI kp {kp2:g}, ki {ki2:g}", pi_controller(kp2, ki2, dt, p_max))
    fmc_ddpg, _ = load_weights(FMC_DDPG_FILE)
    judge("committed FMC-DDPG (weights/default.yaml)", fmc_ddpg)

    starts = {"the PI as a tanh FMC": (np.array(list(pi.weights) + [0.0] * 3), 0.0),
              "the committed FMC-DDPG": (np.array(fmc_ddpg.weights) * fmc_ddpg.scale, fmc_ddpg.bias)}
    for name, (w0, bias) in starts.items():  # the weights move; the bias stays
        judge(f"start: {name} (bound {bound:g} Pa)", tanh_fmc(w0, bias))
        scale = float(np.abs(w0).max())
        t0, count = time.perf_counter(), [0]

        def objective(x):
            count[0] += 1
            return geometric_mean(errors_deg(tanh_fmc(x * scale, bias), validation, config, sim))

        res = minimize(objective, w0 / scale, method="Nelder-Mead", options=dict(maxfev=args.evals))
        row = judge(f"Nelder-Mead from {name}", tanh_fmc(res.x * scale, bias), count[0])
        row.update(weights_pa_per_rad=[float(v) for v in res.x * scale], seconds=round(time.perf_counter() - t0, 1))

    best = min(rows, key=lambda r: r["validation_deg"])
    print(f"\nbest on validation: {best['controller']}: validation {best['validation_deg']:.4f}, "
          f"test {best['test_deg']:.4f} (tuned PI: test {rows[0]['test_deg']:.4f})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(rows=rows, validation_seeds=list(settings.validation_seeds),
                                        increment_bound_pa=bound, mesh_nodes=config.mesh_nodes), indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
