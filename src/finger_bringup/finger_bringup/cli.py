"""`finger`: run the finger's graph from one YAML description and judge the run.

    finger run                          # PI on the test trajectory, lockstep over DDS, then a table and a plot
    finger run --controller pi --steps 400 --trajectory "{kind: sine, amplitude: 0.3}" --out results/x
    finger run --spec my_run.yaml       # any run description (see config/run_pi.yaml)

Every node is its own process (see launcher.py); a monitor in this process listens to the
state and the reference and, when the simulator ends the run, prints the average tracking
error as the paper defines it (Table 5.1) with the maximum error, and writes
results/<run>/tracking.{md,csv,png}.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .launcher import Launcher, LaunchError
from .metrics import markdown_table, tracking_metrics
from .run_spec import RunSpecError, load_run_spec

CONTROLLERS = {
    # choice: (node name, package, executable, params file in config/)
    "pi": ("pi_controller", "fmc_controller", "pi_controller", "pi_controller.yaml"),
}


def config_dir() -> Path:
    """The installed share/finger_bringup/config, or the source tree's when run from it."""
    for base in [Path(sys.prefix) / "share" / "finger_bringup"] + [
            Path(p) / "share" / "finger_bringup" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":") if p]:
        if (base / "config" / "run_pi.yaml").is_file():
            return base / "config"
    return Path(__file__).resolve().parents[1] / "config"


def child_env() -> dict[str, str]:
    """Children find this interpreter's environment first (the lib/ shims start with `env python3`)."""
    bin_dir = str(Path(sys.executable).parent)
    return {"PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""),
            "AMENT_PREFIX_PATH": os.pathsep.join(p for p in [sys.prefix, os.environ.get("AMENT_PREFIX_PATH")] if p)}


def build_spec(args):
    spec = load_run_spec(args.spec or config_dir() / "run_pi.yaml")
    sim = spec.ends_with
    if args.steps is not None:
        spec = spec.with_parameters(sim, {"max_steps": args.steps})
    spec = spec.with_parameters(sim, {"start_after_subscribers": 2})  # the controller and our monitor
    if args.trajectory is not None:
        spec = spec.with_parameters("reference_publisher", {"trajectory": args.trajectory})
    if args.name:
        spec = spec.with_overrides(name=args.name)
    return spec


def evaluate(monitor, spec, out: Path, wall: float) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, theta, ref, u = monitor.series()
    if len(t) == 0:
        raise LaunchError(f"the monitor received {len(monitor.states)} states and {len(monitor.references)} "
                          "references with no stamp in common: nothing to evaluate")
    m = tracking_metrics(t, theta, ref, u)
    table = markdown_table({spec.name: m})
    out.mkdir(parents=True, exist_ok=True)
    head = (f"Run `{spec.name}`: {int(m['samples'])} steps ({m['duration_s']:.2f} s simulated) in {wall:.1f} s wall, "
            f"nodes {', '.join(spec.node_names)}.")
    (out / "tracking.md").write_text(f"# Tracking\n\n{head}\n\n{table}\n")
    np.savetxt(out / "tracking.csv", np.column_stack([t, theta, ref, u]), delimiter=",",
               header="time_s,theta_rad,theta_ref_rad,pressure_pa", comments="")
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    a.plot(t, np.degrees(ref), "k--", lw=1, label="reference θʳ")
    a.plot(t, np.degrees(theta), lw=1.2, label="tip angle θ")
    a.set_ylabel("angle [deg]")
    a.legend(fontsize=8)
    a.set_title(f"{spec.name}: average |θ − θʳ| = {m['mean_abs_deg']:.4f}°, max {m['max_abs_deg']:.3f}°", fontsize=9)
    b.plot(t, u / 1e3, "C1", lw=1)
    b.set_ylabel("pressure [kPa]")
    b.set_xlabel("time [s]")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=120)
    plt.close(fig)
    print(head)
    print(table)
    print(f"wrote {out / 'tracking.png'}, {out / 'tracking.md'}, {out / 'tracking.csv'}")
    return m


def cmd_run(args) -> int:
    try:
        spec = build_spec(args)
    except RunSpecError as exc:
        print(f"finger run: {exc}", file=sys.stderr)
        return 2
    import rclpy

    from .monitor_node import Monitor

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    monitor = Monitor(spec.namespace).start()
    t0 = time.monotonic()
    try:
        with Launcher(spec, env=child_env()) as launcher:
            launcher.run(timeout=args.timeout)
        time.sleep(0.2)  # the last state is in flight
        evaluate(monitor, spec, args.out or Path("results") / spec.name, time.monotonic() - t0)
        return 0
    except LaunchError as exc:
        print(f"finger run: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("finger run: interrupted; all nodes stopped", file=sys.stderr)
        return 130
    finally:
        monitor.stop()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="finger", description="The soft finger's graph: run it and judge it.")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="start the graph, track, then print and plot the tracking error")
    run.add_argument("--spec", type=Path, help="run description YAML (default: config/run_pi.yaml)")
    run.add_argument("--controller", choices=sorted(CONTROLLERS), default="pi")
    run.add_argument("--steps", type=int, help="control steps before the simulator ends the run")
    run.add_argument("--trajectory", help="reference: 'test' or a YAML mapping, e.g. \"{kind: sine}\"")
    run.add_argument("--name", help="run name (names results/<name>)")
    run.add_argument("--out", type=Path, help="folder for tracking.{md,csv,png} (default results/<name>)")
    run.add_argument("--timeout", type=float, default=600.0, help="wall seconds before the run is abandoned")
    args = ap.parse_args(argv)
    return cmd_run(args)


if __name__ == "__main__":
    sys.exit(main())
