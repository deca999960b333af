"""What `finger run` prints and writes when its run ends: the tracking table, CSV and plot."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from finger_common.launcher import LaunchError

from .metrics import markdown_table, tracking_metrics


def write_run_report(spec, t, theta, ref, u, out: Path, wall: float, source: str, timeouts: int = 0) -> dict:
    """Print a finished run's table and write results/<run>/tracking.{md,csv,png}; its metrics.
    ``timeouts``: the steps at which the simulator gave up waiting for a command (from its diagnostics):
    said in the head, since the figure is then not the controller's alone."""
    from .plots import ANGLE, PRESSURE, Curve, tracking_plot

    m = tracking_metrics(t, theta, ref, u)
    if not np.isfinite(m["mean_abs_deg"]):  # never a NaN figure with exit 0
        raise LaunchError(f"the average tracking error from {source} is {m['mean_abs_deg']}: not a figure")
    table = markdown_table({spec.name: m})
    out.mkdir(parents=True, exist_ok=True)
    head = (f"Run `{spec.name}`: {int(m['samples'])} steps ({m['duration_s']:.2f} s simulated) in {wall:.1f} s wall, "
            f"nodes {', '.join(spec.node_names)}; computed from {source}."
            + (f" **TIMEOUTS: the simulator waited in vain for {timeouts} commands and applied its timeout "
               f"policy** (a loaded machine? `--lockstep-timeout`)." if timeouts else ""))
    (out / "tracking.md").write_text(f"# Tracking\n\n{head}\n\n{table}\n")
    np.savetxt(out / "tracking.csv", np.column_stack([t, theta, ref, u]), delimiter=",",
               header="time_s,theta_rad,theta_ref_rad,pressure_pa", comments="")
    tracking_plot(out / "tracking.png", [Curve(spec.name, t, theta, ref, u)], (ANGLE, PRESSURE), height_per_row=2.45,
                  title=f"{spec.name}: average |θ − θʳ| = {m['mean_abs_deg']:.4f}°, max {m['max_abs_deg']:.3f}°")
    print(head)
    print(table)
    print(f"wrote {out / 'tracking.png'}, {out / 'tracking.md'}, {out / 'tracking.csv'}")
    return m
