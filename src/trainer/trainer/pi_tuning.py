"""PI tuning: a grid search of the incremental PI's gains on the objective the learned rows are kept by.

The closed loop runs in process (simulator core, no DDS), 400 steps from rest on the validation
references of the training family (``objective.VALIDATION_SEEDS``, never the test trajectory); the
score is ``objective.ValidationObjective``'s: the geometric mean of the average error in excess of
the feasibility oracle's, in degrees. The grid is logarithmic (factor 2) and
centred on gains that keep the loop stable on the default finger; the best pair is written as
an ``fmc_weights/1`` file (the PI is the linear FMC w = [-(kp + ki dt), kp]) and as the
``pi_controller`` node's params file.
"""
from __future__ import annotations

import datetime
import itertools
import time
from pathlib import Path

import yaml

from finger_sim import FingerConfig
from fmc_controller import pi_controller, save_weights

from .objective import VALIDATION_SEEDS, ValidationObjective, geometric_mean

KP = (1e3, 2e3, 4e3, 8e3, 1.6e4, 3.2e4)
KI = (3.2e5, 6.4e5, 1.28e6, 2.56e6, 5.12e6, 1.024e7)


def tune_pi(kp_grid=KP, ki_grid=KI, seeds=VALIDATION_SEEDS, config: FingerConfig | None = None, progress=None,
            cache: Path | None = None, floors=None) -> dict:
    """Every (kp, ki) of the grid scored; returns the best and the whole table."""
    objective = ValidationObjective(config or FingerConfig(), seeds, cache=cache, floors=floors)
    cfg = objective.config
    t0 = time.perf_counter()
    table = []
    pairs = list(itertools.product(kp_grid, ki_grid))
    for i, (kp, ki) in enumerate(pairs):
        errors = objective.errors(pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max))
        table.append(dict(kp=kp, ki=ki, validation_excess_deg=geometric_mean(objective.excess(errors)),
                          validation_error_deg=geometric_mean(errors)))
        if progress:
            progress(i + 1, len(pairs))
    best = min(table, key=lambda row: row["validation_excess_deg"])
    return dict(best=best, table=table, seeds=list(seeds), wall_time_s=round(time.perf_counter() - t0, 2),
                evaluations=len(pairs), samples=len(pairs) * len(seeds) * objective.steps, dt=cfg.solver.dt,
                p_max=cfg.limits.p_max, objective=objective.describe())


def write_pi(result: dict, folder: Path) -> dict[str, Path]:
    """pi.yaml (fmc_weights/1) and pi_controller.yaml (the node's params file)."""
    folder.mkdir(parents=True, exist_ok=True)
    kp, ki = result["best"]["kp"], result["best"]["ki"]
    provenance = dict(algorithm="PI, grid search on the validation objective (trainer.pi_tuning)",
                      kp=kp, ki=ki, seeds=result["seeds"], training_samples=result["samples"],
                      evaluations=result["evaluations"], wall_time_s=result["wall_time_s"],
                      score_deg=result["best"]["validation_excess_deg"], date=datetime.date.today().isoformat())
    weights = save_weights(folder / "pi.yaml", pi_controller(kp, ki, result["dt"], result["p_max"]), result["dt"],
                           provenance)
    params = folder / "pi_controller.yaml"
    header = (f"# Incremental PI (an FMC with two taps), written by `trainer pi` on {provenance['date']}:\n"
              f"# grid search of {result['evaluations']} (kp, ki) pairs, in-process closed loop, 400 steps on\n"
              f"# random_training(seed) for seeds {', '.join(map(str, result['seeds']))} (never the test trajectory):\n"
              f"# best kp = {kp:g} Pa/rad, ki = {ki:g} Pa/(rad s), {provenance['score_deg']:.4f} deg of error\n"
              f"# in excess of the feasibility oracle's there (geometric mean over the references).\n")
    params.write_text(header + yaml.safe_dump(
        {"/**": {"ros__parameters": {"use_sim_time": True, "kp": float(kp), "ki": float(ki),
                                        "dt": float(result["dt"]), "p_max": float(result["p_max"])}}}, sort_keys=False))
    return dict(weights=weights, params=params)
