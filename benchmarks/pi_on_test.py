"""The PI grid on the `test` trajectory itself (the class's oracle on `test`: what the best PI of the
grid does there), beside the PI that a selection picked: the ratio the reproduction's PI row is
judged by (issue 26: within 1.25x). In process, 400 steps from rest, no ramp (as Table 5.1).

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/pi_on_test.py [--plant physical] \
        [--selected KP KI]
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import itertools  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from finger_sim import FingerSim  # noqa: E402
from finger_sim.config import plant_config  # noqa: E402
from finger_sim.reference import trajectory_from_spec  # noqa: E402
from fmc_controller import pi_controller  # noqa: E402
from trainer.objective import closed_loop  # noqa: E402
from trainer.pi_tuning import KI, KP  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="physical", choices=("physical", "linear"))
    ap.add_argument("--selected", nargs=2, type=float, metavar=("KP", "KI"), help="the selection's choice")
    args = ap.parse_args()
    cfg = plant_config(args.plant)
    sim = FingerSim(cfg)
    test = [trajectory_from_spec("test")]
    print(f"{platform.machine()}, {os.cpu_count()} cores; plant {args.plant}; grid {len(KP)} x {len(KI)}", flush=True)
    t0 = time.perf_counter()
    rows = []
    for kp, ki in itertools.product(KP, KI):
        errors, chatter = closed_loop(pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max), test, cfg, sim, 400,
                                      ramp_in=0.0)
        rows.append((errors[0], chatter[0], kp, ki))
        print(f"kp {kp:>8g}  ki {ki:>9g}: test {errors[0]:.4f} deg, RMS pressure step {chatter[0]:.3f} kPa", flush=True)
    best = min(rows)
    print(f"best on test: kp {best[2]:g}, ki {best[3]:g}: {best[0]:.4f} deg ({best[1]:.3f} kPa); "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    if args.selected:
        kp, ki = args.selected
        chosen = next((r for r in rows if r[2] == kp and r[3] == ki), None)
        if chosen is None:
            errors, chatter = closed_loop(pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max), test, cfg, sim, 400,
                                          ramp_in=0.0)
            chosen = (errors[0], chatter[0], kp, ki)
        print(f"selected: kp {kp:g}, ki {ki:g}: {chosen[0]:.4f} deg ({chosen[1]:.3f} kPa), "
              f"{chosen[0] / best[0]:.2f}x the best on test", flush=True)


if __name__ == "__main__":
    main()
