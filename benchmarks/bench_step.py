"""Steps per second of FingerSim.step against the scikit-fem + spsolve baseline, on one core.

    PYTHONPATH=src/finger_sim python benchmarks/bench_step.py [--law neo_hookean] [--nodes 500] [--steps 400]
    PYTHONPATH=src/finger_sim python benchmarks/bench_step.py --models [--steps 200]

``--p2-static`` times a static solve of the quadratic model (contact off) against scikit-fem's
ElementTriP2 on the same mesh (benchmarks/skfem_p2.py), which reaches the same angle to 1e-8 rad:
the time to the same static error.
``--models`` times the physical models instead (quadratic triangles, wall contact, SDIRK2) on the
same trajectory, so their cost can be set beside their accuracy (finger_characterize --fidelity).
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numba  # noqa: E402
import scipy  # noqa: E402
import skfem  # noqa: E402

from finger_sim.config import FingerConfig, linear_finger  # noqa: E402
from finger_sim.sim import FingerSim  # noqa: E402
from skfem_finger import SkfemFinger  # noqa: E402


def trajectory(n, p_max=25e3):
    """A 10 s raised cosine over the whole pressure range, 0 -> p_max -> 0, repeated."""
    k = np.arange(n)
    return 0.5 * p_max * (1.0 - np.cos(2.0 * np.pi * k / 200.0))


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine()


def run(step, iterations, pressures):
    """(steps/s, mean iterations per step) over the pressures, after one warm-up step."""
    step(0.0)
    its = 0
    t0 = time.perf_counter()
    for p in pressures:
        step(float(p))
        its += iterations()
    dt = time.perf_counter() - t0
    return len(pressures) / dt, its / len(pressures), dt


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="neo_hookean", choices=["neo_hookean", "corotational"])
    ap.add_argument("--nodes", type=int, default=500, help="mesh of the linear model against scikit-fem P1 (default 500)")
    ap.add_argument("--steps", type=int, default=400,
                    help="steps of ours (default two pressure periods of 200 steps)")
    ap.add_argument("--skfem-steps", type=int, default=None,
                    help="steps of the baseline (default steps // 2: one period, the same mean load)")
    ap.add_argument("--models", action="store_true", help="time the element orders, contact and schemes instead")
    ap.add_argument("--p2-static", action="store_true", help="time a quadratic static solve against scikit-fem P2")
    a = ap.parse_args()
    if a.steps < 1:
        ap.error(f"--steps {a.steps}: must be >= 1")
    if a.models:
        return models(a.steps)
    if a.p2_static:
        return p2_static(a.nodes)
    n_ours = a.steps
    n_ref = a.skfem_steps or max(a.steps // 2, 1)
    rows = []
    n_nodes = None
    for mode in ("linearized", "newton"):
        # the linear model, which the scikit-fem baseline implements too
        cfg = linear_finger().replace(**{"solver.mode": mode, "material.law": a.law, "mesh_nodes": a.nodes})
        sim = FingerSim(cfg)
        n_nodes = sim.model.mesh.n_nodes
        ref = SkfemFinger(sim.model)
        ours = run(sim.step, lambda: sim.last.newton_iterations, trajectory(n_ours))
        # the baseline follows the same trajectory from rest, over fewer steps
        base = run(ref.step, lambda: ref.iterations, trajectory(n_ref))
        rows.append((mode, ours, base))

    print(f"finger: law {a.law}, {n_nodes} nodes ({a.nodes} asked), dt {cfg.solver.dt} s, "
          f"pressure 12.5 kPa (1 - cos(2 pi k / 200)), 0 to limits.p_max = {cfg.limits.p_max / 1e3:g} kPa; ours {n_ours} steps, scikit-fem {n_ref} steps")
    print(f"machine: {cpu_model()} ({platform.machine()}), 1 thread; Python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}, "
          f"scikit-fem {skfem.__version__}")
    print()
    print("| implementation | mode | steps/s | Newton iterations/step | speedup of ours |")
    print("|---|---|---:|---:|---:|")
    for mode, ours, base in rows:
        print(f"| finger_sim (numba + qdldl) | {mode} | {ours[0]:.1f} | {ours[1]:.2f} | {ours[0] / base[0]:.1f}x |")
        print(f"| scikit-fem + spsolve | {mode} | {base[0]:.1f} | {base[1]:.2f} | 1x |")


MODELS = [  # (order, nodes, contact, scheme, substeps)
    (1, 500, False, "euler", 1), (1, 500, True, "euler", 1),
    (2, 1100, False, "euler", 1), (2, 1100, True, "euler", 1), (2, 1100, True, "sdirk2", 1),
    (2, 1100, True, "sdirk2", 2), (2, 2000, True, "sdirk2", 1), (2, 4000, True, "sdirk2", 1),
]


def models(n_steps):
    """Steps/s of each physical model over the same 0 -> 10 kPa -> 0 raised cosine (contact's range)."""
    print(f"machine: {cpu_model()} ({platform.machine()}), 1 thread; Python {platform.python_version()}, "
          f"numpy {np.__version__}, numba {numba.__version__}; {n_steps} steps of dt 0.05 s, "
          f"0 -> 10 kPa -> 0 (1 - cos(2 pi k / 200)), newton mode")
    print()
    print("| order | nodes | contact | scheme | substeps | steps/s | Newton iterations/step |")
    print("|---:|---:|---|---|---:|---:|---:|")
    for order, nodes, contact, scheme, sub in MODELS:
        cfg = linear_finger().replace(**{"mesh_order": order, "mesh_nodes": nodes, "contact.enabled": contact,
                                         "solver.scheme": scheme, "solver.substeps": sub, "limits.p_max": 10e3})
        sim = FingerSim(cfg)
        rate, its, _ = run(sim.step, lambda: sim.last.newton_iterations, trajectory(n_steps, 10e3))
        print(f"| {order} | {sim.model.mesh.n_nodes} | {'on' if contact else 'off'} | {scheme} | {sub} | "
              f"{rate:.1f} | {its:.2f} |", flush=True)
    sim = FingerSim(FingerConfig())  # the default: the physical finger by its shipped reduced model
    c = sim.model.config
    rate, its, _ = run(sim.step, lambda: sim.last.newton_iterations, trajectory(n_steps, c.limits.p_max))
    print(f"| {c.mesh_order} | {sim.model.mesh.n_nodes} (default, reduced model) | on | {c.solver.scheme} | "
          f"{c.solver.substeps} | {rate:.1f} | {its:.2f} |", flush=True)


def p2_static(nodes, pressure=12.5e3):
    """Seconds to the static angle at 12.5 kPa by 1.25 kPa continuation: ours against scikit-fem P2, same mesh."""
    import skfem_p2

    from finger_sim.materials import lame
    from finger_sim.model import FingerModel

    cfg = linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": nodes})  # contact off, like skfem_p2
    ours = FingerModel(cfg)
    m, mat = ours.mesh, cfg.material
    soft, stiff = lame(mat.young, mat.poisson), lame(mat.young * mat.limiting_stiffness_ratio, mat.limiting_poisson)
    ref = skfem_p2.SkfemP2Finger(m.nodes, m.connectivity, m.region, m.chambers, m.clamped, [soft[0], stiff[0]],
                                 [soft[1], stiff[1]], cfg.geometry.depth, tip_nodes=(m.tip_face[0], m.tip_face[-1]))
    s = ours.equilibrium(ours.initial_state(), 1.25e3)  # compile and warm up
    t0 = time.perf_counter()
    s = ours.initial_state()
    for p in np.arange(1.25e3, pressure + 1.0, 1.25e3):
        s = ours.equilibrium(s, p)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    theta_ref, _ = ref.static_angle(pressure)
    t_ref = time.perf_counter() - t0
    theta = ours.observe(s).tip_angle
    print(f"machine: {cpu_model()}, 1 thread; quadratic finger, {m.n_nodes} nodes, contact off, static at "
          f"{pressure / 1e3:g} kPa by 1.25 kPa continuation")
    print()
    print("| implementation | θ [deg] | seconds | speed-up of ours |\n|---|---:|---:|---:|")
    print(f"| finger_sim (numba + qdldl) | {np.degrees(theta):.8f} | {t_ours:.3f} | {t_ref / t_ours:.1f}x |")
    print(f"| scikit-fem ElementTriP2 + SuperLU | {np.degrees(theta_ref):.8f} | {t_ref:.3f} | 1x |")


if __name__ == "__main__":
    main()
