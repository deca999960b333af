"""The soak's figure (soak.png)."""
from __future__ import annotations

from pathlib import Path

from .run import Soak


def plot(soak: Soak, facts: dict, path: Path) -> None:
    """Loop rate (per second, and per window outside outages) with the faults, and the RSS change of every
    long-lived process since the warm-up: the figures a reader checks the verdicts against."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    a = soak.args
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for i, f in enumerate(soak.fingers):
        d = soak.observer.diag[f.ns]
        if len(d["t"]) < 2:
            continue
        grid = np.arange(soak.t0, soak.t_stop, 1.0)
        per_s = np.diff(np.interp(grid, d["t"], d["step"]))
        top.plot(grid[:-1] - soak.t0, per_s, color=f"C{i}", lw=0.5, alpha=0.45)
        rows = facts["rates"][f.ns]["rows"]
        if rows:
            xs = [r["start"] for r in rows] + [rows[-1]["start"] + a.rate_window]
            nets = [r["net"] if r["net"] is not None else np.nan for r in rows]
            top.step(xs, nets + nets[-1:], where="post", color=f"C{i}", lw=1.6, label=f"{f.ns}: net per window")
    for fault in soak.faults:
        top.axvline(fault.t - soak.t0, color="k", lw=0.5, alpha=0.25)
    top.set_ylabel("steps / s")
    top.legend(fontsize=7, loc="lower left")
    top.set_title(f"soak {a.stamp}: loop rate (thin: per second; grey lines: faults) and RSS of the long-lived "
                  f"processes", fontsize=9)
    since = soak.t0 + a.warmup
    series = [(inst.name, inst.rss_t, inst.rss_kb) for f in soak.fingers for inst in f.instances
              if inst.number == 1 and inst.how == "end"] + [("soak.py", *soak.self_rss)]
    for name, ts, kb, *_ in series:
        t, v = np.asarray(ts), np.asarray(kb)
        if len(t) > 1 and np.any(t >= since):
            base = v[np.argmax(t >= since)]
            bottom.plot(t - soak.t0, (v - base) / 1024, lw=0.9, ls="--" if name == "soak.py" else "-", label=name)
    bottom.axvline(a.warmup, color="r", lw=0.6, alpha=0.5)
    bottom.set_ylabel("RSS change since the warm-up [MB]")
    bottom.set_xlabel("time since the loops started [s]")
    bottom.legend(fontsize=6, ncol=3)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
