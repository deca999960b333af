"""Where a step of the default plant (its reduced model) spends its time: the compiled pieces of
one Newton iteration timed alone at a state in wall contact, and a cProfile of a command history
(the share of each function, and what is left to Python).

    PYTHONPATH=src/finger_sim:src/finger_common python benchmarks/bench_rom_profile.py [--steps 100]
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


from finger_sim import FingerConfig, FingerSim, contact  # noqa: E402
from finger_sim import rom_kernels as rk  # noqa: E402
from finger_sim.rom import validation_history  # noqa: E402


def per_call(f, n=1000):
    """[us] process time of one call, after a warm-up call."""
    f()
    t0 = time.process_time()
    for _ in range(n):
        f()
    return (time.process_time() - t0) / n * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100, help="steps of the validation history profiled (default 100)")
    a = ap.parse_args()
    sim = FingerSim(FingerConfig())
    m = sim.model
    for _ in range(30):
        sim.step(9e3)
    q = sim.state.q
    xc = m._contact_x(q)
    near = rk._near_pairs(xc, m._pair_local, m._dhat + rk.NEAR_MARGIN)
    gaps = np.array([contact._distance(*xc[i], *xc[j], *xc[k]) for i, j, k in near])
    r = m.modes
    f, K, g, H = np.zeros(r), np.zeros((r, r)), np.zeros(r), np.zeros((r, r))
    dxc = np.random.default_rng(0).standard_normal(xc.shape) * 1e-6
    print(f"{m.description}; at 9 kPa after 30 steps: {len(near)} near pairs of {len(m._pair_local)}, "
          f"{int((gaps < m._dhat).sum())} active\n")
    print("| piece of a Newton iteration | µs a call |\n|---|---:|")
    rows = (
        ("energy, force and tangent of the cubature (one pass, 2 BLAS products)",
         lambda: rk.reduced_energy_force_tangent(m.law, q, m.G, m._GT, m.w, m.mu, m.lam, f, K, True)),
        ("force only", lambda: rk.reduced_energy_force_tangent(m.law, q, m.G, m._GT, m.w, m.mu, m.lam, f, K, False)),
        ("wall node positions (X_c + Phi_c q)", lambda: m._contact_x(q)),
        ("barrier energy, gradient, Hessian over the near pairs",
         lambda: rk.reduced_contact(xc, m._phi_c, near, m._dhat, m._kappa, g, H, True)),
        ("collision test over the near pairs", lambda: contact.max_step(xc, dxc, near[:, 0].copy(), near[:, 1:].copy())),
        ("collision test over every pair", lambda: contact.max_step(xc, dxc, m._pair_node, m._pair_seg)),
        ("near list remade over every pair", lambda: rk._near_pairs(xc, m._pair_local, m._dhat + rk.NEAR_MARGIN)),
        ("30 x 30 solve", lambda: np.linalg.solve(K + np.eye(r) * 1e3, f)),
        ("full positions reconstructed (x = X + Phi q, only when read)", lambda: m.to_x(q)),
    )
    for label, fn in rows:
        print(f"| {label} | {per_call(fn):.1f} |", flush=True)
    history = validation_history(m.config.limits.p_max, m.config.solver.dt, a.steps)
    sim.reset()
    profile = cProfile.Profile()
    t0 = time.process_time()
    profile.enable()
    iterations = substeps = 0
    for p in history:
        res = sim.step(float(p))
        iterations += res.newton_iterations
        substeps += res.substeps
    profile.disable()
    total = time.process_time() - t0
    print(f"\nvalidation history, {a.steps} steps: {a.steps / total:.0f} steps/s under cProfile, "
          f"{iterations / a.steps:.1f} Newton iterations and {substeps / a.steps:.2f} substeps a step, "
          f"{total / iterations * 1e6:.0f} µs an iteration\n")
    out = io.StringIO()
    stats = pstats.Stats(profile, stream=out)
    print("| function | share of the time (own) |\n|---|---:|")
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:8]
    for (file, line, name), (_, _, own, _, _) in rows:
        print(f"| {Path(file).name}:{name} | {100 * own / stats.total_tt:.1f} % |")


if __name__ == "__main__":
    main()
