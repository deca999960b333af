"""Main job of the simulator alone: the finger under a pressure ramp, as a plot and a table.

    finger_ramp [--law neo_hookean] [--p-max 50000] [--out results/ramp]

The pressure rises linearly from 0 to p_max, holds, and falls back: the table lists the
tip angle at a few pressures on the way up, and the plot shows theta against time and
against pressure (the gap between up and down is the damping's lag, not hysteresis).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .config import FingerConfig
from .errors import FingerSimError, StepFailedError
from .sim import FingerSim


def ramp_pressure(t: np.ndarray, p_max: float, rise: float, hold: float) -> np.ndarray:
    """0 -> p_max over ``rise`` seconds, hold, then back to 0 over ``rise`` seconds."""
    up = np.clip(t / rise, 0.0, 1.0)
    down = np.clip((t - rise - hold) / rise, 0.0, 1.0)
    return p_max * (up - down)


def run_ramp(config: FingerConfig, p_max: float, rise: float, hold: float) -> dict[str, np.ndarray]:
    sim = FingerSim(config)
    dt = config.solver.dt
    t = np.arange(1, int(round((2 * rise + hold) / dt)) + 1) * dt
    rows = {k: np.empty(len(t)) for k in ("time", "pressure", "tip_angle", "chord_angle", "volume",
                                          "tip_x", "tip_y", "min_J", "iterations")}
    for k, p in enumerate(ramp_pressure(t, p_max, rise, hold)):
        r = sim.step(p)
        o = r.observation
        for key, val in (("time", o.time), ("pressure", r.pressure_applied), ("tip_angle", o.tip_angle),
                         ("chord_angle", o.chord_angle), ("volume", o.chamber_volume), ("tip_x", o.tip_position[0]),
                         ("tip_y", o.tip_position[1]), ("min_J", r.min_J), ("iterations", r.newton_iterations)):
            rows[key][k] = val
    return rows


def table(rows: dict[str, np.ndarray], p_max: float, n: int = 5) -> str:
    up = np.flatnonzero(np.diff(rows["pressure"], prepend=0.0) > 0)
    lines = ["| pressure [kPa] | tip angle θ [deg] | chord angle [deg] | chamber volume [cm³] | min J |",
             "|---:|---:|---:|---:|---:|"]
    for target in np.linspace(p_max / n, p_max, n):
        k = up[np.argmin(np.abs(rows["pressure"][up] - target))] if len(up) else 0
        lines.append(f"| {rows['pressure'][k] / 1e3:.1f} | {np.degrees(rows['tip_angle'][k]):.2f} | "
                     f"{np.degrees(rows['chord_angle'][k]):.2f} | {rows['volume'][k] * 1e6:.3f} | {rows['min_J'][k]:.3f} |")
    return "\n".join(lines)


def plot(rows, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.plot(rows["time"], np.degrees(rows["tip_angle"]), label="tip angle θ")
    a.set_xlabel("time [s]")
    a.set_ylabel("θ [deg]")
    a2 = a.twinx()
    a2.plot(rows["time"], rows["pressure"] / 1e3, "C1--", label="pressure")
    a2.set_ylabel("pressure [kPa]", color="C1")
    a.set_title("response to the ramp")
    b.plot(rows["pressure"] / 1e3, np.degrees(rows["tip_angle"]))
    b.set_xlabel("pressure [kPa]")
    b.set_ylabel("θ [deg]")
    b.set_title("θ against pressure")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="finger_ramp", description=__doc__.split("\n\n")[0])
    ap.add_argument("--law", choices=["neo_hookean", "corotational"], default="neo_hookean")
    ap.add_argument("--p-max", type=float, default=None, help="peak pressure [Pa] (default: the model's limits.p_max)")
    ap.add_argument("--rise", type=float, default=5.0, help="ramp duration [s]")
    ap.add_argument("--hold", type=float, default=2.0, help="hold at the peak [s]")
    ap.add_argument("--nodes", type=int, default=None, help="mesh node target (default: the physical finger's 8000, run by its reduced model; another target runs the full model)")
    ap.add_argument("--out", type=Path, default=Path("results/ramp"), help="folder for ramp.png, ramp.md, ramp.csv")
    args = ap.parse_args(argv)
    try:
        changes = {"material.law": args.law}
        if args.nodes is not None:
            changes["mesh_nodes"] = args.nodes
        config = FingerConfig().replace(**changes)
        p_max = config.limits.p_max if args.p_max is None else args.p_max
        if not 0 < p_max <= config.limits.p_max:
            raise FingerSimError(f"--p-max {p_max} Pa is outside (0, limits.p_max = {config.limits.p_max} Pa]")
        if not (args.rise > 0 and args.hold >= 0):
            raise FingerSimError("--rise must be > 0 s and --hold >= 0 s")
        t0 = time.perf_counter()
        rows = run_ramp(config, p_max, args.rise, args.hold)
        wall = time.perf_counter() - t0
    except StepFailedError as exc:
        print(f"finger_ramp: simulation failed: {exc}", file=sys.stderr)
        return 1
    except FingerSimError as exc:
        print(f"finger_ramp: {exc}", file=sys.stderr)
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        text = table(rows, p_max)
        steps = len(rows["time"])
        summary = (f"{args.law}, {steps} steps of {config.solver.dt} s, ramp 0 → {p_max / 1e3:g} kPa in {args.rise:g} s, "
                   f"{steps / wall:.0f} steps/s wall (including the first step's JIT compile)")
        (args.out / "ramp.md").write_text(f"# Pressure ramp\n\n{summary}\n\n{text}\n")
        header = ",".join(rows)
        np.savetxt(args.out / "ramp.csv", np.column_stack(list(rows.values())), delimiter=",", header=header, comments="")
        plot(rows, args.out / "ramp.png", summary)
    except OSError as exc:
        print(f"finger_ramp: cannot write results to {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(summary)
    print(text)
    print(f"wrote {args.out / 'ramp.png'}, {args.out / 'ramp.md'}, {args.out / 'ramp.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
