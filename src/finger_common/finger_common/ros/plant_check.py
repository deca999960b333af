"""What a controller was made for against the simulator it runs beside: its dt and p_max.

A controller file carries the control period and pressure limit it was trained or tuned at; run
beside a simulator with another, it would integrate at the wrong rate or clip at the wrong
pressure, silently. The launcher (finger_bringup.runs) passes the simulator's own figures to every
controller node as ``simulator_dt`` and ``simulator_p_max``; 0 (a node started alone) means unknown.
"""
from __future__ import annotations

import math

from rcl_interfaces.msg import ParameterDescriptor

PARAMETERS = {
    "simulator_dt": "the simulator's solver.dt [s], set by the launcher; 0: unknown, not checked",
    "simulator_p_max": "the simulator's limits.p_max [Pa], set by the launcher; 0: unknown, not checked",
}


def mismatch(source: str, dt: float | None, p_max: float | None, simulator_dt: float, simulator_p_max: float) -> str | None:
    """The one-line refusal when ``source``'s dt or p_max differs from the simulator's, else None."""
    for what, mine, theirs, unit, setting in (("dt", dt, simulator_dt, "s", "solver.dt"),
                                               ("p_max", p_max, simulator_p_max, "Pa", "limits.p_max")):
        if mine is not None and theirs > 0 and not math.isclose(float(mine), theirs, rel_tol=1e-9):
            return (f"{source}: {what} {float(mine):g} {unit} differs from the simulator's {setting} {theirs:g} {unit}; "
                    f"use a controller made for this plant")
    return None


def simulator_plant(node) -> tuple[float, float]:
    """(dt [s], p_max [Pa]) of the simulator as the launcher gave them to ``node`` (0: unknown)."""
    values = []
    for name, text in PARAMETERS.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, 0.0, ParameterDescriptor(description=text, read_only=True))
        value = node.get_parameter(name).value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"parameter {name!r} must be a finite number >= 0, got {value!r}")
        values.append(float(value))
    return values[0], values[1]


def check(node, source: str, dt: float | None, p_max: float | None) -> None:
    """Refuse (ValueError: one line, the node exits 2) a controller made for another dt or p_max."""
    problem = mismatch(source, dt, p_max, *simulator_plant(node))
    if problem:
        raise ValueError(problem)
