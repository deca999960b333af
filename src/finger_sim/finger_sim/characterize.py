"""Characterise the default finger: the figures and tables of docs/simulator.md.

    finger_characterize --out docs/figures

Static pressure-angle curves of both laws, step responses and their time-step error, and
the mesh convergence of the static angle. Every number in docs/simulator.md comes from here.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .config import FingerConfig
from .model import FingerModel, FingerSim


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
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    base = FingerConfig()
    p_max = base.limits.p_max
    deg = np.degrees
    print(f"# finger characterisation (default config, p_max = {p_max / 1e3:g} kPa)\n")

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
    ax.set_title(f"default mesh: {mesh.n_nodes} nodes, {len(mesh.triangles)} triangles; chamber walls red, "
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
