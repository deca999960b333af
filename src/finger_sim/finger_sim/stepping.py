"""Time stepping, written once for the full and the reduced model.

A plant (``FingerModel`` or ``ReducedFinger``) provides one implicit stage, ``stage``: the
minimum of an incremental potential in its own coordinates (node positions or reduced
coordinates), and ``angle_error``: how large a displacement error is, as an angle. This module
turns stages into substeps (Alexander's SDIRK2, or backward Euler) and substeps into a control
period:

- fixed: ``solver.substeps`` equal substeps, each halved (down to 1/16) where Newton fails;
- error-controlled (``solver.tolerance`` > 0): substeps whose length is chosen from a local error
  estimate, so that each substep's error in the tip angle (and in the rms displacement over the
  finger's length) stays below the tolerance. Lengths are whole ticks of dt/1024, proposed on a
  grid (powers of two and 1.5 times them), so that a small change of the command leaves them
  unchanged and the sensitivities, which hold them fixed, stay exact. A step to p_max needs substeps of a few ms in its
  first period (the linearisation at rest is unstable under pressure: the walls balloon faster
  than 1/64 s), while steady tracking takes the whole period in one.

The error estimate is the embedded first-order solution of each scheme: for SDIRK2 (stiffly
accurate, b = (1 - g, g)) it is x2 - (x_n + h v1) = g h (v2 - v1); for backward Euler the
difference from the trapezoidal rule, h (v1 - v_n) / 2. Both are O(h^2), so the next substep is
h (tol / err)^(1/2) with a safety factor. The last accepted length is kept in the state
(``FingerState.substep``), so a period starts where the last one ended and a state restored
from a file steps exactly as the one saved.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import NewtonDivergenceError

SDIRK_GAMMA = 1.0 - 1.0 / math.sqrt(2.0)  # the L-stable choice of the two-stage SDIRK
MAX_REFINEMENT = 4  # a failing fixed substep is halved at most four times (1/16 of it)
TICKS = 1024  # error control takes substeps of whole ticks of dt / 1024, never shorter than one
GRID = sorted({1 << k for k in range(11)} | {3 << k for k in range(9)})
"""The substep lengths error control proposes, in ticks: powers of two and 1.5 times them. On a
grid, the lengths of a period are piecewise constant in the command and the state, so the
sensitivities (which hold them fixed) are the exact derivative wherever the choice stays."""
TOLERANCE_RANGE = (1e-7, 0.1)  # [rad] solver.tolerance, when not 0
SAFETY, GROWTH, SHRINK = 0.9, 4.0, 0.2
KEEP_PROPOSAL_BELOW = 0.25
"""A substep cut short by the period's end keeps the longer proposal made before it only if its
own error is below this share of the tolerance: the error grows with the length's square, so
twice that length would still be within the tolerance."""


def sdirk2_second_stage(x1_minus_xn, v_n, h):
    """(c_v, b_v, c_a, b_a) of SDIRK2's second stage from its first (x1 - x_n) and v_n, and v1.

    Stage 2: x2 = x_n + h ((1-g) v1 + g v2), v2 = v_n + h ((1-g) a1 + g a2), with v1 and a1 of
    stage 1; so v2 = (x2 - x_n)/(g h) - b_v and a2 = (x2 - x_n)/(g h)^2 - b_a. The same for full
    positions or reduced coordinates.
    """
    gh = SDIRK_GAMMA * h
    v1 = x1_minus_xn / gh
    a1 = (v1 - v_n) / gh
    b_v = (1.0 - SDIRK_GAMMA) / SDIRK_GAMMA * v1
    b_a = (b_v + v_n + (1.0 - SDIRK_GAMMA) * h * a1) / gh
    return (1.0 / gh, b_v, 1.0 / gh ** 2, b_a), v1


@dataclass
class Period:
    """What advancing one control period took."""

    x: object
    v: object
    iterations: int
    """Newton iterations, rejected substeps included."""
    substeps: int
    """Accepted substeps."""
    rejected: int
    """Substeps tried and not kept: halved after a Newton failure, or over the tolerance."""
    last_substep: float
    """[s] the length error control starts the next period with (0 for fixed substeps)."""
    error: float
    """[rad] the largest accepted local error estimate (0 for fixed substeps)."""


def substep(plant, scheme: str, state0, x, v, p: float, h: float, stages=None):
    """One substep of the scheme: (x, v, Newton iterations, error estimate in x's coordinates).

    SDIRK2 is Alexander's two-stage SDIRK (g = 1 - 1/sqrt 2): second order, L-stable, stiffly
    accurate and one-step; both stages are implicit solves, so the stiff wall modes are damped in
    each. A multistep BDF2 is only first order here (its history straddles the jump of the
    pressure command at every period), and TR-BDF2's trapezoidal stage rings on that jump.

        stage 1: x1 = x_n + g h v1,                  v1 = v_n + g h a1
        stage 2: x2 = x_n + h ((1-g) v1 + g v2),     v2 = v_n + h ((1-g) a1 + g a2)

    ``stages``, a list, receives (x, damping point, velocity, which point that is) of each stage,
    for the sensitivities' replay (finger_sim.sensitivity); the last is "x_n", "predictor"
    (x_n + g h v_n for stage 1, x_n + h v1 for stage 2) or "stage1"."""
    if scheme == "euler":
        x1, its, _ = plant.stage(state0, x, p, h, (1.0 / h, None, 1.0 / h ** 2, v / h), x + h * v, None, True)
        v1 = (x1 - x) / h
        if stages is not None:
            stages.append((x1, x, v1, "x_n"))
        return x1, v1, its, 0.5 * h * (v1 - v)
    gh = SDIRK_GAMMA * h
    x1, i1, d1 = plant.stage(state0, x, p, gh, (1.0 / gh, None, 1.0 / gh ** 2, v / gh), x + gh * v, None, False)
    coef, v1 = sdirk2_second_stage(x1 - x, v, h)
    x2, i2, d2 = plant.stage(state0, x, p, h, coef, x + h * v1, x1, False)
    v2 = (x2 - x) / gh - coef[1]
    if stages is not None:
        stages += [(x1, d1, v1, _kind(d1, x)), (x2, d2, v2, _kind(d2, x, x1))]
    return x2, v2, i1 + i2, gh * (v2 - v1)


def _kind(d, x_n, x1=None):
    """Which point a stage's damping tangent was taken at (the plant returns that very array)."""
    return "x_n" if d is x_n else "stage1" if d is x1 else "predictor"


def _on_grid(ticks: float) -> int:
    """The longest grid length not above ``ticks`` (at least one tick, at most the period)."""
    best = GRID[0]
    for g in GRID:
        if g <= ticks:
            best = g
    return best


def _recorded(plant, scheme, state0, x, v, p, h, record):
    """substep, appending (h, its stages) to ``record`` (a list, or None) once it has succeeded."""
    stages = None if record is None else []
    out = substep(plant, scheme, state0, x, v, p, h, stages)
    if record is not None:
        record.append((h, stages))
    return out


def _halving(plant, scheme, state0, x, v, p, h, depth=0, record=None):
    """A fixed substep; where Newton fails, two halves (down to 1/16). (x, v, iterations, splits)."""
    try:
        x1, v1, its, _ = _recorded(plant, scheme, state0, x, v, p, h, record)
        return x1, v1, its, 0
    except NewtonDivergenceError:
        if depth >= MAX_REFINEMENT:
            raise
    x1, v1, i1, r1 = _halving(plant, scheme, state0, x, v, p, h / 2, depth + 1, record)
    x2, v2, i2, r2 = _halving(plant, scheme, state0, x1, v1, p, h / 2, depth + 1, record)
    return x2, v2, i1 + i2, 1 + r1 + r2


def advance(plant, solver, state0, x, v, p: float, start_substep: float = 0.0, record=None) -> Period:
    """One control period of ``solver.dt`` under pressure p, fixed or error-controlled (see the
    module). ``record``, a list, receives (h, stages) of each accepted substep (see substep)."""
    dt, scheme = solver.dt, solver.scheme
    if not solver.tolerance > 0.0:
        h = dt / solver.substeps
        iterations = splits = 0
        for _ in range(solver.substeps):
            x, v, its, s = _halving(plant, scheme, state0, x, v, p, h, record=record)
            iterations += its
            splits += s
        return Period(x, v, iterations, solver.substeps + splits, splits, 0.0, 0.0)
    tol = solver.tolerance
    # lengths in ticks of dt/1024; the controller's proposals are rounded down onto the grid
    n = _on_grid(start_substep / dt * TICKS if 0.0 < start_substep <= dt else TICKS / solver.substeps)
    t, iterations, accepted, rejected, worst = 0, 0, 0, 0, 0.0
    while t < TICKS:
        left = TICKS - t
        if n >= 0.99 * left:
            n_try = left
        elif n > 0.5 * left:
            n_try = left // 2  # two even pieces rather than one long and one sliver
        else:
            n_try = n
        h_try = dt * n_try / TICKS
        stages = None if record is None else []
        try:
            x1, v1, its, est = substep(plant, scheme, state0, x, v, p, h_try, stages)
            iterations += its
            err = plant.angle_error(x1, est)
        except NewtonDivergenceError:
            if n_try <= 1:
                raise
            rejected += 1
            n = _on_grid(0.25 * n_try)
            continue
        if not math.isfinite(err):
            err = math.inf
        if err > tol and n_try > 1:
            rejected += 1
            n = min(_on_grid(n_try * max(SHRINK, SAFETY * math.sqrt(tol / err))), _on_grid(n_try - 1))
            continue
        x, v, t = x1, v1, t + n_try
        if record is not None:
            record.append((h_try, stages))
        accepted += 1
        worst = max(worst, err)
        grow = GROWTH if err == 0.0 else min(GROWTH, max(1.0, SAFETY * math.sqrt(tol / err)))
        # a substep cut short by the period's end does not limit the next one, unless its own
        # error says the longer one would fail: on a tuned PI's plateaus a whole period came out
        # just over the tolerance and its second half at 0.38 of it, period after period, so the
        # first half's proposal had every period tried whole and rejected (docs/simulator.md)
        keep = n_try < n and err <= KEEP_PROPOSAL_BELOW * tol
        n = max(_on_grid(n_try * grow), n if keep else 0)
    return Period(x, v, iterations, accepted, rejected, dt * min(n, TICKS) / TICKS, worst)
