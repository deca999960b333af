"""The paper's 400-sample claim against a model-based baseline from the same 400 samples, on every
seed: per seed, the first 400 samples of an FMC-DDPG training (its PI-initialised actor with its
exploration noise, on a training reference), an ARX model fitted to them and the FMC tuned on that
model alone (trainer.arx); each FMC scored on `test` on the plant (400 steps from rest, no
ramp-in, as Table 5.1), beside the shipped PI (what FMC-DDPG's actor still is after 400 samples:
it is not updated before `actor_delay` samples) and the shipped direct FMC (the class's ceiling).

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/claim_400.py [--seeds 5] [--robust] \
        [--evaluations 300] [--plant physical]
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from finger_bringup.statistics import mean_ci  # noqa: E402
from finger_sim.config import plant_config  # noqa: E402
from fmc_controller import load_weights, pi_controller  # noqa: E402
from trainer.arx import ArxSettings, model_based_fmc, on_test  # noqa: E402
from trainer.direct import shipped_pi_gains  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--evaluations", type=int, default=300)
    ap.add_argument("--plant", default="physical", choices=("physical", "linear"))
    ap.add_argument("--robust", action="store_true", help="tune on the worst of four ARX models (trainer.arx)")
    args = ap.parse_args()
    config = plant_config(args.plant)
    print(f"{platform.machine()}, {os.cpu_count()} cores, one thread; plant {args.plant}; {args.samples} samples, "
          f"{'the worst of four ARX models' if args.robust else 'ARX na 2 nb 2'}, {args.evaluations} CMA-ES evaluations "
          f"on the model", flush=True)
    pi = pi_controller(*shipped_pi_gains(), config.solver.dt, config.limits.p_max)
    pi_test = on_test(pi, config)
    print(f"the shipped PI (FMC-DDPG's actor after 400 samples): test {pi_test[0]:.4f} deg, {pi_test[1]:.3f} kPa")
    if args.plant == "physical":
        direct, _ = load_weights(ROOT / "src/fmc_controller/weights/fmc_direct.yaml")
        d = on_test(direct, config)
        print(f"the shipped direct FMC (the class's ceiling on the selection score): test {d[0]:.4f} deg, {d[1]:.3f} kPa")
    print("\n| seed | ARX (2, 2) one-step RMS [deg] | its free run [deg] | model cost PI -> FMC [deg] | test [deg] | RMS step [kPa] | s |")
    print("|---:|---:|---:|---|---:|---:|---:|")
    errors = []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        r = model_based_fmc(ArxSettings(samples=args.samples, evaluations=args.evaluations, seed=seed, plant=args.plant,
                                          robust=args.robust))
        e, step = on_test(r["controller"], config)
        errors.append(e)
        f = next((x for x in r["fits"] if (x["na"], x["nb"]) == (2, 2)), r["fit"])  # the (2, 2) model's fit
        print(f"| {seed} | {f['one_step_rms_deg']:.3f} | {f['free_run_mean_abs_deg']:.3f} | "
              f"{r['start_model_cost_deg']:.4f} -> {r['model_cost_deg']:.4f} | {e:.4f} | {step:.3f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)
    est = mean_ci(errors)
    print(f"\nARX-tuned FMC on test over {len(errors)} seeds: {est.text(4)} deg (95 % bootstrap); the PI {pi_test[0]:.4f}; "
          f"ratio to the PI {est.mean / pi_test[0]:.2f}")


if __name__ == "__main__":
    main()
