"""The tracking plot of `finger run`, `finger evaluate` and the report: one function, its panels chosen.

Panels: ``angle`` (θ against θʳ), ``error`` (θ − θʳ) and ``pressure``, one row each, one run or
several overlaid; the report draws one angle row per run. Figures are made without pyplot, so no
global backend state is touched and the callers' own plotting is left alone.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

ANGLE, ERROR, PRESSURE = "angle", "error", "pressure"


@dataclass
class Curve:
    """One run as drawn: its legend label, its colour (None: the axes' next) and, for the error
    panel's legend, a note such as its metrics."""
    label: str
    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    pressure: np.ndarray | None = None
    colour: str | None = None
    note: str = ""

    @classmethod
    def of(cls, run, label: str | None = None, colour: str | None = None, note: str = "") -> "Curve":
        """The curve of an ``evaluate.RunData``."""
        return cls(label or run.name, run.t, run.theta, run.theta_ref, run.pressure, colour, note)


def new_figure(rows: int = 1, height_per_row: float = 3.4):
    """A 9 inch wide figure of ``rows`` axes sharing their x axis, without pyplot."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 0.6 + height_per_row * rows))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")


def tracking_plot(path: Path, curves: Sequence[Curve], panels: Sequence[str] = (ANGLE, ERROR, PRESSURE), *,
                  angle_per_curve: bool = False, title: str = "", height_per_row: float = 2.3,
                  from_zero: bool = False):
    """Draw ``curves`` into the PNG ``path`` and return the figure; ``from_zero`` starts each
    curve's time at 0."""
    rows = []
    for panel in panels:
        if panel == ANGLE and angle_per_curve:
            rows += [(panel, [c]) for c in curves]
        else:
            rows.append((panel, list(curves)))
    fig, axes = new_figure(len(rows), height_per_row)
    for ax, (panel, group) in zip(axes, rows):
        _PANELS[panel](ax, group, from_zero)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    if title:
        axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("time [s]")
    save(fig, path)
    return fig


def _time(curve: Curve, from_zero: bool) -> np.ndarray:
    return curve.t - curve.t[0] if from_zero else curve.t


def _angle(ax, curves: list[Curve], from_zero: bool) -> None:
    first = curves[0]
    ax.plot(_time(first, from_zero), np.degrees(first.theta_ref), "k--", lw=1.1, label="reference θʳ", zorder=3)
    for c in curves:
        ax.plot(_time(c, from_zero), np.degrees(c.theta), color=c.colour, lw=1.2, label=f"θ, {c.label}")
    ax.set_ylabel("tip angle [deg]")


def _error(ax, curves: list[Curve], from_zero: bool) -> None:
    for c in curves:
        ax.plot(_time(c, from_zero), np.degrees(c.theta - c.theta_ref), color=c.colour, lw=1.1,
                label=f"{c.label} ({c.note})" if c.note else c.label)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("tracking error θ − θʳ [deg]")


def _pressure(ax, curves: list[Curve], from_zero: bool) -> None:
    for c in curves:
        if c.pressure is not None:
            ax.plot(_time(c, from_zero), c.pressure / 1e3, color=c.colour, lw=1.0, label=c.label)
    ax.set_ylabel("pressure [kPa]")


_PANELS = {ANGLE: _angle, ERROR: _error, PRESSURE: _pressure}
