"""FMC files (and the PI they start from) on the three objectives issue 26's ceiling is taken on:

- their own training objective: the mean clipped reward per step an RL agent learns from, on 8
  training references through the environment's ramp-in (``ablate_fmc.own_objective``; higher is better);
- the selection score (trainer.objective: excess over the oracle plus the chatter charge, geometric
  mean over the six validation references) [deg];
- `test` in process, 400 steps from rest, no ramp-in, as Table 5.1: average error [deg] and RMS
  pressure step [kPa].

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/fmc_scores.py [--plant physical] \
        [--pi 2000 640000] [--cache runs] FILE ...

``--cache`` is the folder of oracle_floors.json (a study's runs/<name>/ has one), so that the
oracle's floors are not solved again.
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from ablate_fmc import own_objective, test_figures  # noqa: E402
from finger_sim import FingerSim  # noqa: E402
from finger_sim.config import plant_config  # noqa: E402
from fmc_controller import WeightsFileError, load_weights, pi_controller  # noqa: E402
from trainer.direct import shipped_pi_gains  # noqa: E402
from trainer.objective import ValidationObjective  # noqa: E402
from trainer.rl import Settings  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path, help="fmc_weights files")
    ap.add_argument("--plant", default="physical", choices=("physical", "linear"))
    ap.add_argument("--pi", nargs=2, type=float, metavar=("KP", "KI"), help="the PI's gains (default: the shipped PI's)")
    ap.add_argument("--cache", type=Path, default=Path("runs"), help="folder of oracle_floors.json")
    args = ap.parse_args()
    try:  # an unsigned, edited or missing file: one line, before any solve
        files = [(str(f), load_weights(f)[0]) for f in args.files]
    except (OSError, WeightsFileError) as e:
        raise SystemExit(f"fmc_scores: {e}")
    config = plant_config(args.plant)
    settings = Settings(kind="fmc", algorithm="ddpg", plant=args.plant)
    kp, ki = args.pi or shipped_pi_gains()
    print(f"{platform.machine()}, {os.cpu_count()} cores, one thread; plant {args.plant}; the PI kp {kp:g}, ki {ki:g}",
          flush=True)
    objective = ValidationObjective(config, settings.validation_seeds, cache=args.cache)
    sim = FingerSim(config)
    rows = [(f"PI (kp {kp:g}, ki {ki:g})", pi_controller(kp, ki, config.solver.dt, config.limits.p_max))]
    rows += files
    print("\n| controller | own objective | selection [deg] | `test` [deg] | RMS step [kPa] | s |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, controller in rows:
        t0 = time.perf_counter()
        own = own_objective(controller, settings, sim)
        selection = objective.score(controller)
        error, step = test_figures(controller, sim)
        print(f"| {label} | {own:+.5f} | {selection:.4f} | {error:.5f} | {step:.3f} | {time.perf_counter() - t0:.0f} |",
              flush=True)


if __name__ == "__main__":
    main()
