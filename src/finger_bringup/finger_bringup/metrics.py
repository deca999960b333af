"""Tracking metrics of a run, from plain arrays (no ROS): the paper's Table 5.1 error and more."""
from __future__ import annotations

import numpy as np


def tracking_metrics(t, theta, theta_ref, pressure=None) -> dict[str, float]:
    """Errors in degrees, as people read them; inputs in SI (s, rad, Pa).

    ``mean_abs_deg`` is the paper's average tracking error, 1/(N+1) sum_t |theta_t - theta^r_t|
    (Table 5.1). Also the maximum and RMS error, the mean error after the first second (the
    start-up transient excluded), and with the pressure the control effort (mean pressure) and
    smoothness (RMS of its change per step).
    """
    t, theta, theta_ref = (np.asarray(a, float) for a in (t, theta, theta_ref))
    if not (len(t) == len(theta) == len(theta_ref)) or len(t) == 0:
        raise ValueError(f"need equally long, non-empty series, got {len(t)}, {len(theta)}, {len(theta_ref)}")
    e = np.degrees(theta - theta_ref)
    after = e[t - t[0] >= 1.0]
    out = dict(samples=float(len(e)), duration_s=float(t[-1] - t[0]), mean_abs_deg=float(np.mean(np.abs(e))),
               max_abs_deg=float(np.max(np.abs(e))), rms_deg=float(np.sqrt(np.mean(e ** 2))),
               mean_abs_after_1s_deg=float(np.mean(np.abs(after))) if len(after) else float("nan"))
    if pressure is not None:
        u = np.asarray(pressure, float)
        out["mean_pressure_kpa"] = float(np.mean(u) / 1e3)
        out["pressure_step_rms_kpa"] = float(np.sqrt(np.mean(np.diff(u) ** 2)) / 1e3) if len(u) > 1 else 0.0
    return out


COLUMNS = [("mean_abs_deg", "average error [deg] (Table 5.1)"), ("max_abs_deg", "max error [deg]"),
           ("rms_deg", "RMS error [deg]"), ("mean_abs_after_1s_deg", "average error after 1 s [deg]"),
           ("mean_pressure_kpa", "mean pressure [kPa]"), ("pressure_step_rms_kpa", "RMS pressure step [kPa]"),
           ("samples", "samples")]


def markdown_table(rows: dict[str, dict[str, float]]) -> str:
    """One row per run (its name), the COLUMNS present in the metrics."""
    cols = [(k, label) for k, label in COLUMNS if any(k in m for m in rows.values())]
    lines = ["| run | " + " | ".join(label for _, label in cols) + " |", "|---|" + "---:|" * len(cols)]
    for name, m in rows.items():
        cells = [f"{m[k]:.0f}" if k == "samples" else f"{m[k]:.5f}" if k.endswith("deg") else f"{m[k]:.3f}"
                 for k, _ in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
