"""The feasibility oracle: the model-based lower bound of every tracking table.

Each control step it solves, on the simulator's own model, for the pressure in the range the
limits allow (``[0, p_max]``, narrowed by ``limits.max_rate`` if set) that puts the next tip
angle on the next reference value, and saturates at the nearer end of that range where no
pressure does. No controller that sees only θ can do better step by step, so wherever the
oracle's error is not ~0 the reference itself is not followable by this finger; that is what
``followability`` measures.

    oracle = Oracle(FingerSim(config).model)     # a controller core: initial_state() / act()
    run = follow(oracle.model, reference, steps=400)
    run.error_deg, run.saturated                   # per sample; which steps hit a limit

It is a controller like the others (``act(memory, theta, preview) -> (pressure, memory)``);
its memory is the model state it predicts. In a graph it runs its own copy of the plant, so
it tracks perfectly only if that copy is the simulator's: ``OracleMemory.mismatch`` is the
measured minus the predicted θ of the last step, which the node reports.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .errors import FingerSimError, StepFailedError
from .model import FingerState, StepResult

THETA_TOLERANCE = 1e-7
"""[rad] the solve stops when the next θ is this close to the target (6e-6 deg)."""
PRESSURE_TOLERANCE = 1e-3
"""[Pa] or when the bracket on the pressure is this narrow."""
BRACKET_FRACTION = 0.01
"""The first bracket around the pressure already applied, as a fraction of the range; it grows
fourfold until it holds the root or reaches an end of the range."""


@dataclass(frozen=True)
class OracleMemory:
    state: FingerState
    """The model state the oracle predicts for the finger."""
    mismatch: float = 0.0
    """Measured minus predicted θ [rad] at the last act (0 when the copy is the plant)."""
    saturated: str = ""
    """'' if the last target was reachable, else 'min' or 'max' (the end of the range used), or 'hold'
    (the reference was not a finite number: the last pressure is held, as the simulator would)."""


class Oracle:
    """The pressure that puts θ(t+dt) on θʳ(t+dt), found by a bracketed root solve on the model."""

    def __init__(self, model):
        self.model = model
        self.dt = float(model.config.solver.dt)
        self.last: StepResult | None = None

    def initial_state(self) -> OracleMemory:
        return OracleMemory(self.model.initial_state())

    def act(self, memory: OracleMemory, theta: float, reference_preview: Sequence[float]):
        """(pressure, next memory): the next preview point (the only one if there is one) is the target."""
        target = float(reference_preview[1] if len(reference_preview) > 1 else reference_preview[0])
        predicted = self.model.observe(memory.state).tip_angle
        if math.isfinite(target):
            pressure, result, saturated = self.solve(memory.state, target)
        else:  # nothing to aim at: hold, and keep the copy of the plant in step with the finger
            pressure = memory.state.pressure
            result, saturated = self.model.step(memory.state, pressure), "hold"
        self.last = result
        return pressure, OracleMemory(result.state, float(theta) - predicted, saturated)

    def range(self, state: FingerState) -> tuple[float, float]:
        """The lowest and highest pressure the limits let the next step apply (the model's own limit)."""
        lo, _ = self.model.limit(-math.inf, state.pressure)
        hi, _ = self.model.limit(math.inf, state.pressure)
        return lo, hi

    def solve(self, state: FingerState, target: float) -> tuple[float, StepResult, str]:
        """(pressure, its step, '' | 'min' | 'max') for one step from ``state`` towards ``target`` [rad]."""
        lo, hi = self.range(state)
        trials: dict[float, StepResult] = {}

        def theta_after(p: float) -> float:
            if p not in trials:
                trials[p] = self.model.step(state, p)
            return trials[p].observation.tip_angle - target

        if hi <= lo:  # the rate limit leaves one pressure
            f = theta_after(lo)
            return lo, trials[lo], "min" if f > THETA_TOLERANCE else "max" if f < -THETA_TOLERANCE else ""
        # bracket the root outwards from the pressure already applied: the answer is usually near it,
        # and a step to an end of the range is the model's most expensive one (a large jump)
        p0 = min(max(state.pressure, lo), hi)
        f0 = theta_after(p0)
        if abs(f0) <= THETA_TOLERANCE:
            return p0, trials[p0], ""
        width = BRACKET_FRACTION * (hi - lo)
        a, fa, b, fb = (p0, f0, None, None) if f0 < 0.0 else (None, None, p0, f0)
        while True:
            if f0 < 0.0:  # θ falls short: raise the pressure
                p = min(a + width, hi)
                try:
                    fp = theta_after(p)
                except StepFailedError:  # the model cannot take the whole range: search where it can
                    p, fp = self._highest_feasible(theta_after, a, p)
                    if fp <= 0.0:
                        return p, trials[p], "max" if fp < -THETA_TOLERANCE else ""
                if fp >= 0.0:
                    b, fb = p, fp
                    break
                a, fa = p, fp
                if p >= hi:
                    return hi, trials[hi], "max" if fp < -THETA_TOLERANCE else ""
            else:  # θ overshoots: lower it
                p = max(b - width, lo)
                fp = theta_after(p)
                if fp <= 0.0:
                    a, fa = p, fp
                    break
                b, fb = p, fp
                if p <= lo:
                    return lo, trials[lo], "min" if fp > THETA_TOLERANCE else ""
            width *= 4.0
        if abs(fa) <= THETA_TOLERANCE:
            return a, trials[a], ""
        if abs(fb) <= THETA_TOLERANCE:
            return b, trials[b], ""
        p = _regula_falsi(theta_after, a, fa, b, fb)
        return p, trials[p], ""

    @staticmethod
    def _highest_feasible(theta_after: Callable[[float], float], lo: float, hi: float) -> tuple[float, float]:
        good, bad = lo, hi
        for _ in range(30):
            mid = 0.5 * (good + bad)
            try:
                theta_after(mid)
                good = mid
            except StepFailedError:
                bad = mid
            if bad - good < PRESSURE_TOLERANCE:
                break
        return good, theta_after(good)


def _regula_falsi(f: Callable[[float], float], a: float, fa: float, b: float, fb: float) -> float:
    """The root of an increasing f in [a, b] (fa < 0 < fb): Illinois-modified false position, which
    converges superlinearly on θ(p), nearly linear over one step, and never leaves the bracket."""
    side = 0
    for _ in range(60):
        p = b - fb * (b - a) / (fb - fa)
        p = min(max(p, a), b)
        fp = f(p)
        if abs(fp) <= THETA_TOLERANCE or b - a <= PRESSURE_TOLERANCE:
            return p
        if fp < 0.0:
            a, fa = p, fp
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = p, fp
            if side == 1:
                fa *= 0.5
            side = 1
    return p


@dataclass(frozen=True)
class OracleRun:
    t: np.ndarray
    """Sample times [s] (k dt, k = 0..steps-1), as a controller's run samples them."""
    theta: np.ndarray
    theta_ref: np.ndarray
    pressure: np.ndarray
    """The pressure applied in the step that starts at each sample [Pa]."""
    saturated: np.ndarray
    """Per step: True where the next reference value was out of reach (a limit was used)."""

    @property
    def error_deg(self) -> np.ndarray:
        return np.degrees(np.abs(self.theta - self.theta_ref))


def follow(model, reference, steps: int) -> OracleRun:
    """The oracle from rest on ``reference`` for ``steps`` samples, as ``errors_deg`` samples a controller.
    ``reference``: a function of t [s] -> θʳ [rad], or a spec ``trajectory_from_spec`` reads ("test",
    "file.csv", {"kind": "sine", ...}); a spec it cannot read is one ValueError naming the problem."""
    if steps < 1:
        raise ValueError(f"oracle: steps must be >= 1, got {steps}")
    if not callable(reference):
        from .reference import trajectory_from_spec

        try:
            reference = trajectory_from_spec(reference)
        except (ValueError, TypeError, OSError) as exc:
            raise ValueError(f"oracle: cannot read the reference {reference!r}: {exc}") from None
    oracle = Oracle(model)
    memory = oracle.initial_state()
    dt = oracle.dt
    t = np.arange(steps) * dt
    theta, ref, pressure, saturated = (np.zeros(steps) for _ in range(4))
    saturated = saturated.astype(bool)
    for k in range(steps):
        theta[k] = model.observe(memory.state).tip_angle
        ref[k] = float(reference(t[k]))
        try:
            pressure[k], memory = oracle.act(memory, theta[k], [ref[k], float(reference(t[k] + dt))])
        except FingerSimError as exc:
            raise FingerSimError(f"oracle: the model failed at t = {t[k]:.4g} s: {exc}") from None
        saturated[k] = bool(memory.saturated)
    return OracleRun(t, theta, ref, pressure, saturated)


def followability(run: OracleRun, after: float = 1.0, tolerance_deg: float = 0.01) -> dict:
    """How followable a reference is: the oracle's mean and max error after ``after`` seconds, the
    samples above ``tolerance_deg`` there, and the time spans where the oracle saturates."""
    late = run.t >= after - 1e-12
    err = run.error_deg
    spans, start = [], None
    for k, s in enumerate(run.saturated):
        if s and start is None:
            start = k
        if start is not None and (not s or k == len(run.saturated) - 1):
            end = k if s else k - 1
            spans.append((float(run.t[start]), float(run.t[end] + (run.t[1] - run.t[0] if len(run.t) > 1 else 0))))
            start = None
    return dict(mean_deg=float(err.mean()), max_deg=float(err.max()),
                mean_after_deg=float(err[late].mean()) if late.any() else float("nan"),
                max_after_deg=float(err[late].max()) if late.any() else float("nan"),
                samples_above=int((err[late] > tolerance_deg).sum()), after_s=after, tolerance_deg=tolerance_deg,
                saturated_spans_s=spans, followable=bool(late.any() and err[late].max() <= tolerance_deg))
