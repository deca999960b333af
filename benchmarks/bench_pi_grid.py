"""The PI's grid as a study runs it (36 gain pairs, the six validation references, 400 steps each,
one process): its wall time, the plant steps it ran, the pairs stopped once they could not win,
and its choice; with ``--whole``, every pair run to the end as before (several times longer).

    PYTHONPATH=src/finger_sim:src/finger_common:src/fmc_controller:src/trainer python benchmarks/bench_pi_grid.py \
        [--plant physical] [--whole] [--kp 1000 2000 ...] [--ki 320000 ...]
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from finger_sim.config import plant_config  # noqa: E402
from trainer.objective import VALIDATION_SEEDS, oracle_floors  # noqa: E402
from trainer.pi_tuning import KI, KP, tune_pi  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="physical", choices=("physical", "linear"))
    ap.add_argument("--whole", action="store_true", help="run every pair to the end (no stopping)")
    ap.add_argument("--kp", type=float, nargs="+", default=list(KP))
    ap.add_argument("--ki", type=float, nargs="+", default=list(KI))
    args = ap.parse_args()
    config = plant_config(args.plant)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as cache:
        floors = oracle_floors(config, VALIDATION_SEEDS, cache=cache)
    print(f"{platform.processor() or platform.machine()}, one thread; the oracle's floors {time.perf_counter() - t0:.0f} s "
          "(a study computes them once)")
    result = tune_pi(args.kp, args.ki, VALIDATION_SEEDS, config=config, floors=floors, stop_losing=not args.whole)
    for row in result["table"]:
        stopped = row["stopped_after_steps"]
        print(f"kp {row['kp']:8g}  ki {row['ki']:9g}  score {row['validation_excess_deg']:.4f} deg"
              + (f"  (a bound: stopped after {stopped} of 400 steps)" if stopped else ""))
    b = result["best"]
    print(f"{args.plant} plant, {'whole' if args.whole else 'losing pairs stopped'}: {result['wall_time_s']:.0f} s, "
          f"{result['samples']} plant steps ({result['evaluations']} pairs x 6 x 400 = {result['evaluations'] * 2400}), "
          f"{result['stopped']} pairs stopped; best kp {b['kp']:g}, ki {b['ki']:g}: {b['validation_excess_deg']:.4f} deg")


if __name__ == "__main__":
    main()
