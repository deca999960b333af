"""The default plant as users get it (FingerSim(FingerConfig()): the physical finger by its shipped
reduced model): steps per second on one core, and its transient at the control period against
the same model with 64 SDIRK2 substeps.

    PYTHONPATH=src/finger_sim python benchmarks/bench_default.py [--steps 200] [--no-transient]
"""
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "finger_sim"))

from finger_sim import FingerConfig, FingerSim  # noqa: E402
from finger_sim.characterize import rise_time  # noqa: E402
from finger_sim.rom import validation_history  # noqa: E402

SCHEMES = (("sdirk2", 64), ("sdirk2", 2), ("sdirk2", 4), ("sdirk2", 8), ("euler", 2))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps of the validation history (default 200)")
    ap.add_argument("--no-transient", action="store_true", help="only the speed")
    a = ap.parse_args()
    if a.steps < 1:
        ap.error(f"--steps {a.steps}: must be >= 1")
    t0 = time.perf_counter()
    sim = FingerSim(FingerConfig())
    start = time.perf_counter() - t0
    c = sim.model.config
    print(f"machine: {platform.processor() or platform.machine()}, 1 thread; {sim.model.description}; "
          f"p_max {c.limits.p_max:g} Pa; built in {start:.2f} s")
    history = validation_history(c.limits.p_max, c.solver.dt, a.steps)
    sim.step(0.0)
    sim.reset()
    iterations, t0 = 0, time.perf_counter()
    for p in history:
        iterations += sim.step(float(p)).newton_iterations
    seconds = time.perf_counter() - t0
    print(f"validation history ({a.steps} steps): {a.steps / seconds:.1f} steps/s, "
          f"{iterations / a.steps:.2f} Newton iterations/step")
    if a.no_transient:
        return
    print("\n| step to | scheme × substeps | θ(0.25 s) | θ(0.5 s) | θ(1 s) | 63 % rise [s] | error at 0.25 / 0.5 / 1 s, rise |")
    print("|---:|---|---:|---:|---:|---:|---|")
    for p in (c.limits.p_max / 2, c.limits.p_max):
        ref = None
        for scheme, sub in SCHEMES:
            s = FingerSim(FingerConfig().replace(**{"solver.scheme": scheme, "solver.substeps": sub}))
            theta = np.array([s.step(p).observation.tip_angle for _ in range(40)])
            row = np.array([theta[4], theta[9], theta[19], rise_time(theta, c.solver.dt)])
            ref = row if ref is None else ref
            err = " / ".join(f"{e:+.1f} %" for e in 100 * (row / ref - 1))
            print(f"| {p / 1e3:g} kPa | {scheme} × {sub} | {np.degrees(row[0]):.2f} | {np.degrees(row[1]):.2f} | "
                  f"{np.degrees(row[2]):.2f} | {row[3]:.3f} | {err if sub < 64 else 'reference'} |", flush=True)


if __name__ == "__main__":
    main()
