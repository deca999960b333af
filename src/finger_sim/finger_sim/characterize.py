"""Characterise the default finger: the figures and tables of docs/simulator.md.

    finger_characterize --out docs/figures
    finger_characterize --fidelity [--max-nodes 16000]

Static pressure-angle curves of both laws, step responses and their time-step error, and
the mesh convergence of the static angle. ``--fidelity`` prints the study of the physical
model instead: mesh refinement of both element orders with and without wall contact (with the
Richardson limit of the three finest quadratic meshes), and the time-step error of both
schemes at the control period. Every number in docs/simulator.md comes from here.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .config import FingerConfig, linear_finger
from .model import FingerModel
from .sim import FingerSim


def static_curve(model: FingerModel, pressures) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip angle, chord angle and min J at each pressure, by continuation from rest."""
    s = model.initial_state()
    theta, chord, min_j = [], [], []
    for p in pressures:
        s = model.equilibrium(s, p)
        o = model.observe(s)
        theta.append(o.tip_angle)
        chord.append(o.chord_angle)
        min_j.append(model.min_J(s))
    return np.array(theta), np.array(chord), np.array(min_j)


def step_response(model: FingerModel, p: float, n_steps: int) -> np.ndarray:
    sim = FingerSim(model=model)
    return np.array([sim.step(p).observation.tip_angle for _ in range(n_steps)])


def mesh_convergence(config: FingerConfig, p: float, node_counts) -> list[tuple[int, float, float]]:
    """(nodes, static tip angle, seconds to build and solve) for each mesh target."""
    rows = []
    for n in node_counts:
        t0 = time.perf_counter()
        m = FingerModel(config.replace(mesh_nodes=n))
        s = m.initial_state()
        for q in np.linspace(p / 4, p, 4):
            s = m.equilibrium(s, q)
        rows.append((m.mesh.n_nodes, m.observe(s).tip_angle, time.perf_counter() - t0))
    return rows


def richardson(h_values, theta_values) -> tuple[float, float, float]:
    """(limit, observed order, error estimate) from three solutions on meshes of sizes h (coarse
    to fine, h ~ 1/sqrt(nodes)), fitting theta = limit + c h^q through the three."""
    from scipy.optimize import brentq

    (h1, h2, h3), (t1, t2, t3) = h_values, theta_values
    ratio = (t1 - t2) / (t2 - t3)
    if not ratio > 0:
        return t3, float("nan"), abs(t3 - t2)

    def gap(q):
        return (h1 ** q - h2 ** q) / (h2 ** q - h3 ** q) - ratio

    try:
        q = brentq(gap, 0.05, 8.0)
    except ValueError:
        return t3, float("nan"), abs(t3 - t2)
    c = (t2 - t3) / (h2 ** q - h3 ** q)
    limit = t3 - c * h3 ** q
    return limit, q, abs(limit - t3)


def static_angles(config: FingerConfig, pressures, step=1.25e3) -> tuple[int, list[float], float, float]:
    """(nodes, static theta at each pressure, smallest gap [m], seconds) by continuation in 1.25 kPa steps."""
    t0 = time.perf_counter()
    m = FingerModel(config)
    s, out, gap = m.initial_state(), [], np.inf
    for p in np.arange(step, max(pressures) + 0.5 * step, step):
        s = m.equilibrium(s, p)
        o = m.observe(s)
        gap = min(gap, o.min_gap)
        if any(abs(p - q) < 1e-6 for q in pressures):
            out.append(o.tip_angle)
    return m.mesh.n_nodes, out, gap, time.perf_counter() - t0


def rise_time(theta: np.ndarray, dt: float) -> float:
    """63 % rise time of a step response sampled every dt from t = dt, by linear interpolation."""
    target = 0.632 * theta[-1]
    k = int(np.argmax(theta >= target))
    if k == 0:
        return dt * target / theta[0]
    return (k + (target - theta[k - 1]) / (theta[k] - theta[k - 1])) * dt


def fidelity(max_nodes: int, p_max: float) -> None:
    """Print the fidelity study: refinement of both orders with and without contact, time steps of both schemes."""
    deg = np.degrees
    with_contact = (p_max / 4, p_max / 2, p_max)
    without = (5e3, 12.5e3, 25e3)
    print(f"# finger fidelity study (neo_hookean; contact studied to p_max = {p_max / 1e3:g} kPa)\n")
    for contact, pressures in ((True, with_contact), (False, without)):
        print(f"## static tip angle, contact {'on' if contact else 'off'}\n")
        print("| order | nodes | " + " | ".join(f"θ({p / 1e3:g} kPa) [deg]" for p in pressures)
              + " | smallest gap [mm] | time [s] |")
        print("|---:|---:|" + "---:|" * len(pressures) + "---:|---:|")
        p2_rows = []
        for order, counts in ((1, (500, 2000, 8000)), (2, (1100, 2000, 4000, 8000, 16000, 32000))):
            for n in counts:
                if n > max_nodes:
                    continue
                cfg = linear_finger().replace(**{"mesh_order": order, "mesh_nodes": n, "contact.enabled": contact,
                                                 "limits.p_max": max(pressures)})
                nodes, angles, gap, sec = static_angles(cfg, pressures)
                if order == 2:
                    p2_rows.append((nodes, angles))
                print(f"| {order} | {nodes} | " + " | ".join(f"{deg(a):.3f}" for a in angles)
                      + f" | {gap * 1e3:.3f} | {sec:.1f} |", flush=True)
        if len(p2_rows) >= 3:
            h = [1.0 / np.sqrt(r[0]) for r in p2_rows[-3:]]
            lims = [richardson(h, [r[1][k] for r in p2_rows[-3:]]) for k in range(len(pressures))]
            print("| Richardson (3 finest P2) | | " + " | ".join(f"{deg(L):.2f} ± {deg(e):.2f} (q = {q:.2f})" for L, q, e in lims)
                  + " | | |")
            for nodes, angles in p2_rows:
                print(f"| P2 {nodes} against the limit | | " + " | ".join(f"{(a / L - 1) * 100:+.1f} %" for a, (L, _, _) in zip(angles, lims))
                      + " | | |")
        print()
    print("## step response against the time-converged one (order 2, 1 100 nodes, contact on, dt = 0.05 s)\n")
    print("| step to | scheme | substeps | θ(0.25 s) | θ(0.5 s) | θ(1 s) | 63 % rise [s] | error at 0.25 / 0.5 / 1 s, rise | steps/s |")
    print("|---:|---|---:|---:|---:|---:|---:|---|---:|")
    base = linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "contact.enabled": True, "limits.p_max": p_max})
    mesh = FingerModel(base).mesh
    for p in (p_max / 2, p_max):
        ref = None
        for scheme, sub in (("sdirk2", 64), ("euler", 1), ("euler", 4), ("sdirk2", 1), ("sdirk2", 2), ("sdirk2", 4)):
            model = FingerModel(base.replace(**{"solver.scheme": scheme, "solver.substeps": sub}), mesh=mesh)
            t0 = time.perf_counter()
            theta = step_response(model, p, 60)
            rate = 60 / (time.perf_counter() - t0)
            row = np.array([theta[4], theta[9], theta[19], rise_time(theta, base.solver.dt)])
            ref = row if ref is None else ref
            err = " / ".join(f"{e:+.1f} %" for e in 100 * (row / ref - 1))
            print(f"| {p / 1e3:g} kPa | {scheme} | {sub} | {deg(row[0]):.2f} | {deg(row[1]):.2f} | {deg(row[2]):.2f} | "
                  f"{row[3]:.3f} | {err if sub < 64 else 'reference'} | {rate:.1f} |", flush=True)


def _finish(fig, ax, path, xlabel, ylabel, title):
    """Label, grid and legend a one-axes figure, save it and free it."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="finger_characterize", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--max-nodes", type=int, default=16000, help="finest mesh of the convergence study")
    ap.add_argument("--fidelity", action="store_true",
                    help="print the fidelity study (both element orders, contact, both schemes) instead")
    ap.add_argument("--contact-p-max", type=float, default=10e3,
                    help="[Pa] the pressure range of the fidelity study with contact (default 10 kPa)")
    args = ap.parse_args(argv)
    if args.max_nodes < 500:
        ap.error(f"--max-nodes {args.max_nodes}: must be >= 500")
    if args.fidelity:
        fidelity(args.max_nodes, args.contact_p_max)
        return 0
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    # the linear model (the earlier default), whose refinement and time-step studies are cheap; the
    # physical default is characterised by --fidelity and benchmarks/bench_rom.py
    base = linear_finger()
    p_max = base.limits.p_max
    deg = np.degrees
    print(f"# finger characterisation (the linear model, linear_finger(), p_max = {p_max / 1e3:g} kPa)\n")

    # 0. the default mesh
    mesh = FingerModel(base).mesh
    fig, ax = plt.subplots(figsize=(10, 2.6))
    ax.tripcolor(mesh.nodes[:, 0] * 1e3, mesh.nodes[:, 1] * 1e3, mesh.triangles, facecolors=mesh.region.astype(float),
                 cmap="Pastel1", alpha=0.6)
    ax.triplot(mesh.nodes[:, 0] * 1e3, mesh.nodes[:, 1] * 1e3, mesh.triangles, lw=0.4, color="k")
    for loop in mesh.chambers:
        ax.plot(*(mesh.nodes[np.r_[loop, loop[0]]] * 1e3).T, "r-", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"linear model's mesh: {mesh.n_nodes} nodes, {len(mesh.triangles)} triangles; chamber walls red, "
                 "limiting layer at the bottom", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "mesh.png", dpi=110)
    plt.close(fig)

    # 1. static curves, beyond p_max to show where each law stands
    pressures = np.arange(1, 29) * 1.25e3
    fig, ax = plt.subplots(figsize=(6, 4))
    print("## static pressure-angle curve\n\n| p [kPa] | θ NH [deg] | chord NH [deg] | min J NH | θ corot. [deg] | chord corot. [deg] | min J corot. |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    curves = {}
    for law in ("neo_hookean", "corotational"):
        m = FingerModel(base.replace(**{"material.law": law, "limits.p_max": 1e5}))
        curves[law] = static_curve(m, pressures)
        ax.plot(pressures / 1e3, deg(curves[law][0]), label=f"{law}: tip angle θ")
        ax.plot(pressures / 1e3, deg(curves[law][1]), "--", label=f"{law}: chord angle")
    for k in range(3, len(pressures), 4):
        nh, cr = curves["neo_hookean"], curves["corotational"]
        print(f"| {pressures[k] / 1e3:.1f} | {deg(nh[0][k]):.2f} | {deg(nh[1][k]):.2f} | {nh[2][k]:.3f} | "
              f"{deg(cr[0][k]):.2f} | {deg(cr[1][k]):.2f} | {cr[2][k]:.3f} |")
    ax.axvline(p_max / 1e3, color="k", lw=0.8, ls=":", label="default p_max")
    _finish(fig, ax, args.out / "static_curve.png", "chamber pressure [kPa]", "angle [deg]",
            "static pressure-angle curve (500-node mesh)")

    # 2. step responses and their time-step error
    n = 60
    t = np.arange(1, n + 1) * base.solver.dt
    fig, ax = plt.subplots(figsize=(6, 4))
    print("\n## step response (neo_hookean, dt = 0.05 s)\n\n| step to | substeps | θ(0.25 s) | θ(0.5 s) | θ(1 s) | θ(3 s) | 63 % rise time [s] |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for p in (p_max / 2, p_max):
        for sub in (1, 16):
            theta = step_response(FingerModel(base.replace(**{"solver.substeps": sub})), p, n)
            rise = t[np.argmax(theta >= 0.632 * theta[-1])]
            ax.plot(t, deg(theta), label=f"{p / 1e3:g} kPa, {sub} substep{'s' if sub > 1 else ''}")
            print(f"| {p / 1e3:g} kPa | {sub} | {deg(theta[4]):.2f} | {deg(theta[9]):.2f} | {deg(theta[19]):.2f} | "
                  f"{deg(theta[-1]):.2f} | {rise:.2f} |")
    _finish(fig, ax, args.out / "step_response.png", "time [s]", "tip angle θ [deg]",
            "step response, control period 0.05 s")

    # 3. mesh convergence of the static angle at p_max / 2
    counts = [n for n in (250, 500, 1000, 2000, 4000, 8000, 16000, 32000) if n <= args.max_nodes]
    rows = mesh_convergence(base, p_max / 2, counts)
    finest = rows[-1][1]
    print(f"\n## mesh convergence of the static tip angle at {p_max / 2e3:g} kPa\n")
    print("| nodes | θ [deg] | against the finest | build + solve [s] |\n|---:|---:|---:|---:|")
    for nodes, theta, sec in rows:
        print(f"| {nodes} | {deg(theta):.3f} | {(theta / finest - 1) * 100:+.1f} % | {sec:.2f} |")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogx([r[0] for r in rows], [deg(r[1]) for r in rows], "o-")
    ax.set_xlabel("mesh nodes")
    ax.set_ylabel(f"static θ at {p_max / 2e3:g} kPa [deg]")
    ax.set_title("mesh convergence (neo_hookean)")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(args.out / "mesh_convergence.png", dpi=120)
    plt.close(fig)
    print(f"\nwrote {args.out}/mesh.png, static_curve.png, step_response.png, mesh_convergence.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
