"""Reference trajectories θʳ(t) for the tracking task: pure numpy, no ROS.

A trajectory is a callable object: ``traj(t)`` gives the desired tip angle [rad] at time
``t`` [s] (a float for a scalar ``t``, an array of the same shape for an array), with a
``name``, a ``duration`` (its natural length [s]; before 0 it holds the first value, past
``duration`` it holds the last) and ``describe()`` (plain, JSON-serialisable data for
provenance; ``trajectory_from_spec(traj.describe()["spec"])`` rebuilds the same trajectory).
Everything is deterministic; the random kinds are seeded.

    test_trajectory()                       # the fixed 20 s test reference (held out from training)
    sine(amplitude, offset, frequency, phase, duration)
    chirp(f0, f1, amplitude, offset, phase, duration)              # linear sweep f0 -> f1
    smooth_steps(levels, hold, transition, duration)               # cosine transitions
    smoothed_random(seed, correlation_time, low, high, duration)   # random knots, PCHIP, clipped
    constant(value, duration)
    random_training(seed, duration=20.0)    # one of sine/chirp/smooth_steps/smoothed_random
    CsvTrajectory(path)                     # columns time,angle [s, rad] or time,angle_deg
    trajectory_from_spec(spec)              # "test", "file.csv", {"kind": "sine", ...}, YAML text
    preview(traj, t0, dt, n)                # θʳ at t0, t0+dt, ..., t0+(n-1)dt

Ranges. The finger reaches θ from 0 to about 1.70 rad statically (25 kPa). The test
trajectory stays within [0.15, 1.10] rad and every ``random_training`` draw within
[TRAINING_LOW, TRAINING_HIGH] = [0.05, 1.4] rad. The explicit constructors do not restrict
their values (a sine may be asked to go below 0, which the finger cannot follow).
"""
from __future__ import annotations

import csv
import hashlib
import inspect
import io
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

DT = 0.05
"""The control period [s]."""
TRAINING_LOW = 0.05
"""Lower bound of the training family's angles [rad]."""
TRAINING_HIGH = 1.4
"""Upper bound of the training family's angles [rad] (the finger's static maximum is ~1.70)."""
TRAINING_KINDS = ("sine", "chirp", "smooth_steps", "smoothed_random")
"""The kinds ``random_training`` draws from, with equal probability."""
TRAINING_F_MIN, TRAINING_F_MAX = 0.05, 1.2
"""Frequency range [Hz] of the training sines and chirps (log-uniform)."""
TRAINING_MAX_RATE = 2.5
"""Cap on the peak rate [rad/s] of the training sines and chirps (amplitude x 2π f)."""


# ----------------------------------------------------------------------------- validation

def _fail(kind: str, name: str, problem: str) -> ValueError:
    return ValueError(f"{kind}: parameter '{name}' {problem}")


def _number(kind: str, name: str, value: Any, *, lo: float | None = None, lo_open: bool = False,
            hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(kind, name, f"must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise _fail(kind, name, f"must be finite, got {x!r}")
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise _fail(kind, name, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
    if hi is not None and x > hi:
        raise _fail(kind, name, f"must be <= {hi:g}, got {x:g}")
    return x


def _seed(kind: str, value: Any, name: str = "seed") -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise _fail(kind, name, f"must be a non-negative integer, got {value!r}")
    return int(value)


def _numbers(kind: str, name: str, value: Any, *, lo: float | None = None, lo_open: bool = False,
             min_len: int = 1) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise _fail(kind, name, f"must be a list of numbers, got {value!r}")
    if len(value) < min_len:
        raise _fail(kind, name, f"needs at least {min_len} value(s), got {len(value)}")
    return tuple(_number(kind, f"{name}[{i}]", v, lo=lo, lo_open=lo_open) for i, v in enumerate(value))


def _cosine_blend(s: np.ndarray) -> np.ndarray:
    """0 -> 1 on s in [0, 1] with zero slope at both ends (C1)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0.0, 1.0))


# ----------------------------------------------------------------------------- base class

class Trajectory:
    """Base of every reference: subclasses set ``kind``, ``name``, ``duration`` and implement
    ``_eval(t)`` for a 1-D array of t in [0, duration] and ``spec()``."""

    kind: str = "trajectory"
    name: str
    duration: float

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        arr = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"trajectory {self.name!r}: time must be finite, got {t!r}")
        tc = np.clip(arr, 0.0, self.duration).reshape(-1)
        out = self._eval(tc).reshape(arr.shape)
        return float(out) if arr.ndim == 0 else out

    def _eval(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def spec(self) -> dict:
        """Plain data that ``trajectory_from_spec`` turns back into this trajectory."""
        raise NotImplementedError  # pragma: no cover - abstract

    def _extra(self) -> dict:
        return {}

    def describe(self) -> dict:
        """Plain data for provenance: kind, name, duration, the rebuildable spec, the range
        of θʳ sampled every 10 ms, and whatever the kind adds."""
        n = int(min(100_000, max(2, math.ceil(self.duration / 0.01) + 1)))
        v = self(np.linspace(0.0, self.duration, n))
        d = {"kind": self.kind, "name": self.name, "duration": float(self.duration), "spec": self.spec(),
             "range": [float(v.min()), float(v.max())], "initial": float(v[0]), "final": float(v[-1])}
        d.update(self._extra())
        return d

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}, {self.duration:g} s>"


# ----------------------------------------------------------------------------- simple kinds

class Constant(Trajectory):
    kind = "constant"

    def __init__(self, value: float = 0.5, duration: float = 20.0):
        self.value = _number(self.kind, "value", value)
        self.duration = _number(self.kind, "duration", duration, lo=0.0, lo_open=True)
        self.name = f"constant({self.value:g})"

    def _eval(self, t):
        return np.full(t.shape, self.value)

    def spec(self):
        return {"kind": self.kind, "value": self.value, "duration": self.duration}


class Sine(Trajectory):
    """θʳ(t) = offset + amplitude · sin(2π · frequency · t + phase), phase in rad."""

    kind = "sine"

    def __init__(self, amplitude: float = 0.3, offset: float = 0.7, frequency: float = 0.2,
                 phase: float = 0.0, duration: float = 20.0):
        k = self.kind
        self.amplitude = _number(k, "amplitude", amplitude, lo=0.0)
        self.offset = _number(k, "offset", offset)
        self.frequency = _number(k, "frequency", frequency, lo=0.0)
        self.phase = _number(k, "phase", phase)
        self.duration = _number(k, "duration", duration, lo=0.0, lo_open=True)
        self.name = f"sine({self.amplitude:.3g} rad, {self.frequency:.3g} Hz)"

    def _eval(self, t):
        return self.offset + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t + self.phase)

    def spec(self):
        return {"kind": self.kind, "amplitude": self.amplitude, "offset": self.offset,
                "frequency": self.frequency, "phase": self.phase, "duration": self.duration}


class Chirp(Trajectory):
    """Linear sweep: θʳ(t) = offset + amplitude · sin(phase + 2π (f0 t + (f1 − f0) t² / (2 duration))),
    the instantaneous frequency going from f0 at t = 0 to f1 at t = duration [Hz]."""

    kind = "chirp"

    def __init__(self, f0: float = 0.05, f1: float = 1.0, amplitude: float = 0.2, offset: float = 0.7,
                 phase: float = 0.0, duration: float = 20.0):
        k = self.kind
        self.f0 = _number(k, "f0", f0, lo=0.0)
        self.f1 = _number(k, "f1", f1, lo=0.0)
        self.amplitude = _number(k, "amplitude", amplitude, lo=0.0)
        self.offset = _number(k, "offset", offset)
        self.phase = _number(k, "phase", phase)
        self.duration = _number(k, "duration", duration, lo=0.0, lo_open=True)
        self.name = f"chirp({self.f0:.3g} -> {self.f1:.3g} Hz, {self.amplitude:.3g} rad)"

    def _eval(self, t):
        arg = self.phase + 2.0 * np.pi * (self.f0 * t + (self.f1 - self.f0) * t * t / (2.0 * self.duration))
        return self.offset + self.amplitude * np.sin(arg)

    def spec(self):
        return {"kind": self.kind, "f0": self.f0, "f1": self.f1, "amplitude": self.amplitude,
                "offset": self.offset, "phase": self.phase, "duration": self.duration}


class SmoothSteps(Trajectory):
    """Holds ``levels[0]`` for ``hold[0]`` s, moves to ``levels[1]`` over ``transition`` s along
    a half cosine (zero slope at both ends), holds it for ``hold[1]`` s, and so on. ``hold`` is
    one number for every level or one per level. The natural duration is
    sum(hold) + (len(levels) − 1) · transition; ``duration`` overrides it (cut short, or the
    last level held)."""

    kind = "smooth_steps"

    def __init__(self, levels: Sequence[float] = (0.2, 0.8, 0.4, 1.0), hold: float | Sequence[float] = 2.0,
                 transition: float = 0.5, duration: float | None = None):
        k = self.kind
        self.levels = _numbers(k, "levels", levels)
        if isinstance(hold, (Sequence, np.ndarray)) and not isinstance(hold, (str, bytes)):
            holds = _numbers(k, "hold", hold, lo=0.0)
            if len(holds) != len(self.levels):
                raise _fail(k, "hold", f"needs one value per level ({len(self.levels)}), got {len(holds)}")
            self.hold: float | tuple[float, ...] = holds
        else:
            self.hold = _number(k, "hold", hold, lo=0.0)
            holds = (self.hold,) * len(self.levels)
        self.transition = _number(k, "transition", transition, lo=0.0, lo_open=True)
        natural = sum(holds) + (len(self.levels) - 1) * self.transition
        if duration is None:
            if natural <= 0.0:
                raise _fail(k, "hold", "and 'transition' give a zero duration")
            self.duration = natural
            self._explicit_duration = False
        else:
            self.duration = _number(k, "duration", duration, lo=0.0, lo_open=True)
            self._explicit_duration = True
        # breakpoints: the start of each transition
        starts, t = [], 0.0
        for h in holds[:-1]:
            t += h
            starts.append(t)
            t += self.transition
        self._starts = np.array(starts)
        self._lo, self._hi = min(self.levels), max(self.levels)
        self.name = f"smooth_steps({len(self.levels)} levels, {self.transition:.3g} s transitions)"

    def _eval(self, t):
        lv = np.asarray(self.levels)
        out = np.full(t.shape, lv[0])
        for i, t0 in enumerate(self._starts):
            out = out + (lv[i + 1] - lv[i]) * _cosine_blend((t - t0) / self.transition)
        return np.clip(out, self._lo, self._hi)

    def spec(self):
        hold = list(self.hold) if isinstance(self.hold, tuple) else self.hold
        d = {"kind": self.kind, "levels": list(self.levels), "hold": hold, "transition": self.transition}
        if self._explicit_duration:
            d["duration"] = self.duration
        return d


def _pchip_slopes(h: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fritsch–Carlson slopes (monotone in each interval, so no overshoot of the knots), zero at the ends."""
    delta = np.diff(y) / h
    d = np.zeros_like(y)
    if len(y) > 2:
        d0, d1 = delta[:-1], delta[1:]
        h0, h1 = h[:-1], h[1:]
        w1, w2 = 2.0 * h1 + h0, h1 + 2.0 * h0
        same = d0 * d1 > 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            hm = (w1 + w2) / (w1 / d0 + w2 / d1)
        d[1:-1] = np.where(same, hm, 0.0)
    return d


class SmoothedRandom(Trajectory):
    """Random knots every ``correlation_time`` s, uniform in [low, high] (drawn with
    ``numpy.random.default_rng(seed)``), joined by a monotone cubic (PCHIP: C1, no overshoot
    between knots), zero slope at the ends, clipped to [low, high]."""

    kind = "smoothed_random"

    def __init__(self, seed: int = 0, correlation_time: float = 1.0, low: float = TRAINING_LOW,
                 high: float = TRAINING_HIGH, duration: float = 20.0):
        k = self.kind
        self.seed = _seed(k, seed)
        self.correlation_time = _number(k, "correlation_time", correlation_time, lo=0.0, lo_open=True)
        self.low = _number(k, "low", low)
        self.high = _number(k, "high", high)
        if self.high <= self.low:
            raise _fail(k, "high", f"must be > low ({self.low:g}), got {self.high:g}")
        self.duration = _number(k, "duration", duration, lo=0.0, lo_open=True)
        n = max(2, int(math.ceil(self.duration / self.correlation_time - 1e-9)) + 1)
        if n > 1_000_000:
            raise _fail(k, "correlation_time", f"gives too many knots ({n}) for duration {self.duration:g}")
        rng = np.random.default_rng(self.seed)
        self._tk = np.arange(n) * self.correlation_time
        self._yk = rng.uniform(self.low, self.high, n)
        self._dk = _pchip_slopes(np.diff(self._tk), self._yk)
        self.name = f"smoothed_random(seed {self.seed}, {self.correlation_time:.3g} s)"

    def _eval(self, t):
        tk, yk, dk = self._tk, self._yk, self._dk
        i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
        h = tk[i + 1] - tk[i]
        s = (t - tk[i]) / h
        s2, s3 = s * s, s * s * s
        out = ((2 * s3 - 3 * s2 + 1) * yk[i] + (s3 - 2 * s2 + s) * h * dk[i]
               + (-2 * s3 + 3 * s2) * yk[i + 1] + (s3 - s2) * h * dk[i + 1])
        return np.clip(out, self.low, self.high)

    def spec(self):
        return {"kind": self.kind, "seed": self.seed, "correlation_time": self.correlation_time,
                "low": self.low, "high": self.high, "duration": self.duration}


# lower-case builders, the names the specs use
def constant(value: float = 0.5, duration: float = 20.0) -> Constant:
    return Constant(value, duration)


def sine(amplitude: float = 0.3, offset: float = 0.7, frequency: float = 0.2, phase: float = 0.0,
         duration: float = 20.0) -> Sine:
    return Sine(amplitude, offset, frequency, phase, duration)


def chirp(f0: float = 0.05, f1: float = 1.0, amplitude: float = 0.2, offset: float = 0.7, phase: float = 0.0,
          duration: float = 20.0) -> Chirp:
    return Chirp(f0, f1, amplitude, offset, phase, duration)


def smooth_steps(levels: Sequence[float] = (0.2, 0.8, 0.4, 1.0), hold: float | Sequence[float] = 2.0,
                 transition: float = 0.5, duration: float | None = None) -> SmoothSteps:
    return SmoothSteps(levels, hold, transition, duration)


def smoothed_random(seed: int = 0, correlation_time: float = 1.0, low: float = TRAINING_LOW,
                    high: float = TRAINING_HIGH, duration: float = 20.0) -> SmoothedRandom:
    return SmoothedRandom(seed, correlation_time, low, high, duration)


# ----------------------------------------------------------------------------- the stress trajectory

STRESS_SEGMENTS: tuple[tuple[float, float, str, str, tuple[float, ...]], ...] = (
    # (t0, t1, label, shape, params); shapes: hold(value), ramp(start, end) along a half cosine,
    # cos(offset, amplitude, frequency) = offset + amplitude cos(2π f (t − t0))
    (0.0, 1.0, "start", "hold", (0.15,)),
    (1.0, 4.0, "slow rise", "ramp", (0.15, 0.90)),
    (4.0, 6.0, "plateau", "hold", (0.90,)),
    (6.0, 10.0, "slow sine 0.25 Hz", "cos", (0.70, 0.20, 0.25)),
    (10.0, 12.0, "moderate sine 0.5 Hz", "cos", (0.75, 0.15, 0.5)),
    (12.0, 15.0, "rapid sine 1 Hz", "cos", (0.75, 0.15, 1.0)),
    (15.0, 15.25, "fast step down", "ramp", (0.90, 0.50)),
    (15.25, 16.0, "hold low", "hold", (0.50,)),
    (16.0, 16.25, "fast step up", "ramp", (0.50, 1.10)),
    (16.25, 17.0, "hold high", "hold", (1.10,)),
    (17.0, 19.5, "slow return", "ramp", (1.10, 0.15)),
    (19.5, 20.0, "end", "hold", (0.15,)),
)


class StressTrajectory(Trajectory):
    """The test reference until the feasible one replaced it (``stress``): 20 s (400 control
    steps of 0.05 s), θʳ within [0.15, 1.10] rad, continuous and C1 everywhere (every
    junction has zero slope on both sides), with slow and rapid parts:

    ===========  ==========================================================  ==============
    time [s]     shape                                                       peak |dθʳ/dt|
    ===========  ==========================================================  ==============
    0 – 1        hold 0.15 rad (θʳ(0) = 0.15, a small step from rest)        0
    1 – 4        slow rise 0.15 → 0.90 rad, half-cosine                      0.39 rad/s
    4 – 6        plateau 0.90 rad                                            0
    6 – 10       slow sine 0.25 Hz, 0.70 ± 0.20 rad, one period (0.90 →      0.31 rad/s
                 0.50 → 0.90)
    10 – 12      moderate sine 0.5 Hz, 0.75 ± 0.15 rad, one period (a good   0.47 rad/s
                 controller tracks it)
    12 – 15      rapid sine 1 Hz, 0.75 ± 0.15 rad, three periods (about      0.94 rad/s
                 the finger's bandwidth: challenging)
    15 – 15.25   fast smooth step down 0.90 → 0.50 rad, half-cosine           2.5 rad/s
    15.25 – 16   hold 0.50 rad
    16 – 16.25   fast smooth step up 0.50 → 1.10 rad, half-cosine             3.8 rad/s
    16.25 – 17   hold 1.10 rad (the highest value, where the finger is slower)
    17 – 19.5    slow return 1.10 → 0.15 rad, half-cosine                    0.60 rad/s
    19.5 – 20    hold 0.15 rad
    ===========  ==========================================================  ==============

    The sines start and end at a crest (0.90 rad), so they join their neighbours with zero
    slope. Its two fast steps (15–15.3 s, 16–16.55 s) and its start at 0.15 rad from rest are
    beyond what the finger can do at 0 or p_max: the feasibility oracle cannot follow those 17
    samples either (``finger_sim.oracle``), and they set every controller's maximum error. It is
    kept to measure how controllers behave past the finger's limits.
    """

    kind = "stress"

    def __init__(self):
        self.name = "stress"
        self.duration = 20.0
        self.segments = STRESS_SEGMENTS
        self._bounds = np.array([s[0] for s in STRESS_SEGMENTS[1:]])

    def _eval(self, t):
        out = np.empty(t.shape)
        idx = np.searchsorted(self._bounds, t, side="right")
        for k, (t0, t1, _label, shape, p) in enumerate(self.segments):
            m = idx == k
            if not m.any():
                continue
            tt = t[m]
            if shape == "hold":
                out[m] = p[0]
            elif shape == "ramp":
                out[m] = p[0] + (p[1] - p[0]) * _cosine_blend((tt - t0) / (t1 - t0))
            else:  # cos
                out[m] = p[0] + p[1] * np.cos(2.0 * np.pi * p[2] * (tt - t0))
        return out

    def spec(self):
        return {"kind": self.kind}

    def _extra(self):
        return {"segments": [{"t0": t0, "t1": t1, "label": label, "shape": shape, "params": list(p)}
                             for t0, t1, label, shape, p in self.segments]}


def _smoothed_ramp(s: np.ndarray, b: float) -> np.ndarray:
    """max(s, 0) with its corner replaced by a parabola on [-b, b]: C1, curvature 1/(2b)."""
    return np.where(s <= -b, 0.0, np.where(s >= b, s, (s + b) ** 2 / (4.0 * b)))


TEST_RATE_CHANGES: tuple[tuple[float, float], ...] = (
    # (time [s], change of the ramp rate there [rad/s]); each corner is a parabola of TEST_BLEND s
    (0.5, +0.25), (2.9, -0.25),                  # rise from rest 0 -> 0.60 rad at 0.25 rad/s
    (4.0, +0.25), (6.0, -0.55),                  # ramp up at 0.25 rad/s, straight into
    (8.0, +0.50), (9.4, -0.20),                  # a ramp down at 0.30 rad/s, then up at 0.20 rad/s
    (16.0, -0.25), (18.4, +0.25),                # final ramp down at 0.25 rad/s, hold
)
TEST_BLEND = 0.5
"""Duration [s] of each parabolic corner of the ramps."""
TEST_MULTISINE = dict(t0=10.0, t1=15.5, tones=((0.10, 0.35, 0.0), (0.05, 0.90, 1.0)))
"""A two-tone multisine (amplitude [rad], frequency [Hz], phase [rad]) under a sin² window on [t0, t1]."""


class TestTrajectory(Trajectory):
    """The default test reference: 20 s (400 control steps of 0.05 s) that this finger can follow.

    It was chosen by a rule stated before any controller was run on it:

    1. **shapes the training family never draws**: constant-rate ramps meeting at parabolic
       corners (a trapezoidal-velocity move, the robot-arm classic; the family has cosine steps
       between holds, single sines, chirps and random splines) and a two-tone multisine
       (0.35 Hz + 0.90 Hz, incommensurate) under a sin² window;
    2. **rates at most about half of what the finger does open loop at that angle**: from rest
       at p_max it rises at 2.1 rad/s at 0 rad, 0.9 at 0.8 rad and 0.5 at 1.2 rad; released
       from p_max it falls at 1.5 rad/s at 1 rad and 0.6 at 0.15 rad (default plant, measured
       with the model); the ramps here are 0.20-0.30 rad/s, the multisine's peak 0.43;
    3. **it starts at 0 rad with zero slope**, where the finger rests, so no controller starts
       with an error it cannot remove;
    4. **the oracle follows it** (``finger_sim.oracle``) to at most 0.01° after the first
       second on the default plant; a test checks it.

    ============  ====================================================  ============
    time [s]      shape                                                 rate [rad/s]
    ============  ====================================================  ============
    0 – 0.25      hold 0 rad (the finger at rest)
    0.25 – 3.15   rise 0 → 0.60 rad                                     0.25
    3.15 – 3.75   hold 0.60 rad
    3.75 – 9.65   ramps 0.60 → 1.07 → 0.52 → 0.78 rad, parabolic        0.25 / 0.30 /
                  corners (0.5 s) in place of the apexes                0.20
    9.65 – 10     hold 0.78 rad
    10 – 15.5     two-tone multisine 0.10 sin(2π 0.35 τ) + 0.05         0.43 peak
                  sin(2π 0.90 τ + 1) under sin²(π τ / 5.5), τ = t − 10
    15.5 – 15.75  hold 0.78 rad
    15.75 – 18.65 ramp down 0.78 → 0.18 rad                             0.25
    18.65 – 20    hold 0.18 rad
    ============  ====================================================  ============

    On the default plant the oracle follows it to 5.5e-6° at worst with 0–15.7 kPa, the tuned
    PI to 0.153° on average (0.702° on ``stress``).
    """

    __test__ = False  # not a pytest test class
    kind = "test"

    def __init__(self):
        self.name = "test"
        self.duration = 20.0

    def _eval(self, t):
        out = np.zeros(t.shape)
        for t_k, dv in TEST_RATE_CHANGES:
            out += dv * _smoothed_ramp(t - t_k, 0.5 * TEST_BLEND)
        m = TEST_MULTISINE
        span = m["t1"] - m["t0"]
        inside = (t > m["t0"]) & (t < m["t1"])
        tau = t[inside] - m["t0"]
        tones = sum(a * np.sin(2.0 * np.pi * f * tau + ph) for a, f, ph in m["tones"])
        out[inside] += np.sin(np.pi * tau / span) ** 2 * tones
        return out

    def spec(self):
        return {"kind": self.kind}

    def _extra(self):
        return {"rate_changes": [list(c) for c in TEST_RATE_CHANGES], "blend_s": TEST_BLEND,
                "multisine": {"t0": TEST_MULTISINE["t0"], "t1": TEST_MULTISINE["t1"],
                              "tones": [list(x) for x in TEST_MULTISINE["tones"]]}}


def test_trajectory() -> TestTrajectory:
    """The default test trajectory, one the finger can follow (see ``TestTrajectory``)."""
    return TestTrajectory()


def stress_trajectory() -> StressTrajectory:
    """The earlier test trajectory, with steps beyond the finger's limits (see ``StressTrajectory``)."""
    return StressTrajectory()


test_trajectory.__test__ = False  # keep pytest from collecting it when imported into a test module


# ----------------------------------------------------------------------------- the training family

def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _amplitude_offset(rng: np.random.Generator, low: float, high: float, f_max: float) -> tuple[float, float]:
    """An amplitude (>= 0.05 rad where the range allows, peak rate <= TRAINING_MAX_RATE) and an
    offset such that offset ± amplitude lies inside [low, high] with a 1e-9 relative margin."""
    a_hi = min(0.5 * (high - low), TRAINING_MAX_RATE / (2.0 * math.pi * f_max)) / (1.0 + 1e-9)
    a_lo = min(0.05, a_hi)
    amp = float(rng.uniform(a_lo, a_hi))
    m = amp * (1.0 + 1e-9)
    return amp, float(rng.uniform(low + m, high - m))


def random_training(seed: int, duration: float = 20.0, low: float = TRAINING_LOW,
                    high: float = TRAINING_HIGH) -> Trajectory:
    """One training reference drawn with ``numpy.random.default_rng(seed)``: the same seed
    gives the same trajectory. The kind is one of ``TRAINING_KINDS`` with equal probability:

    - sine: frequency log-uniform in [0.05, 1.2] Hz, phase uniform in [0, 2π), amplitude
      uniform from 0.05 rad up to the most that fits [low, high] and keeps the peak rate
      amplitude·2πf <= 2.5 rad/s, offset uniform where offset ± amplitude fits;
    - chirp: f0 and f1 log-uniform in [0.05, 1.2] Hz (either direction), amplitude as above
      for the higher one;
    - smooth_steps: levels uniform in [low, high], each held 0.4–3 s, transitions 0.1–1 s,
      as many levels as fill ``duration``;
    - smoothed_random: knots every 0.3–3 s.

    Every value stays within [low, high] (default [0.05, 1.4] rad). ``describe()["spec"]`` is
    ``{"kind": "random", "seed": ..., ...}``; ``describe()["drawn"]`` is the concrete spec.
    """
    k = "random"
    seed = _seed(k, seed)
    duration = _number(k, "duration", duration, lo=0.0, lo_open=True)
    low = _number(k, "low", low)
    high = _number(k, "high", high)
    if high <= low:
        raise _fail(k, "high", f"must be > low ({low:g}), got {high:g}")
    rng = np.random.default_rng(seed)
    kind = TRAINING_KINDS[int(rng.integers(len(TRAINING_KINDS)))]
    traj: Trajectory
    if kind == "sine":
        f = _log_uniform(rng, TRAINING_F_MIN, TRAINING_F_MAX)
        phase = float(rng.uniform(0.0, 2.0 * math.pi))
        amp, off = _amplitude_offset(rng, low, high, f)
        traj = Sine(amp, off, f, phase, duration)
    elif kind == "chirp":
        f0 = _log_uniform(rng, TRAINING_F_MIN, TRAINING_F_MAX)
        f1 = _log_uniform(rng, TRAINING_F_MIN, TRAINING_F_MAX)
        phase = float(rng.uniform(0.0, 2.0 * math.pi))
        amp, off = _amplitude_offset(rng, low, high, max(f0, f1))
        traj = Chirp(f0, f1, amp, off, phase, duration)
    elif kind == "smooth_steps":
        transition = float(rng.uniform(0.1, 1.0))
        levels, holds, t = [], [], 0.0
        while True:
            levels.append(float(rng.uniform(low, high)))
            holds.append(float(rng.uniform(0.4, 3.0)))
            t += holds[-1]
            if t >= duration:
                break
            t += transition
        traj = SmoothSteps(levels, holds, transition, duration)
    else:
        ct = float(rng.uniform(0.3, 3.0))
        traj = SmoothedRandom(int(rng.integers(2**31)), ct, low, high, duration)
    drawn = traj.spec()
    traj.name = f"random[{seed}]:{traj.name}"
    origin = {"kind": "random", "seed": seed, "duration": duration, "low": low, "high": high}
    traj.spec = lambda: dict(origin)  # type: ignore[method-assign]
    traj._extra = lambda: {"drawn": drawn}  # type: ignore[method-assign]
    return traj


# ----------------------------------------------------------------------------- CSV

class CsvTrajectory(Trajectory):
    """A reference read from a CSV file with a header: a ``time`` column [s] (each >= 0,
    strictly increasing) and an ``angle`` column [rad] or an ``angle_deg`` column [deg]
    (not both); other columns are ignored, blank lines and lines starting with '#' are
    skipped. Linear interpolation between rows, the first and last values held outside.
    The duration is the last time. Bad input raises ``ValueError`` with a one-line message
    naming the file and the row (its line number in the file) or column."""

    kind = "csv"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        where = f"reference CSV {str(self.path)!r}"
        from finger_common.files import InputFileError, read_bytes

        if not self.path.exists():
            raise ValueError(f"{where}: file not found")
        try:
            raw = read_bytes(self.path, what="reference CSV")
        except InputFileError as e:
            raise ValueError(f"{where}: {str(e).removeprefix(f'{self.path}: ')}") from None
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise ValueError(f"{where}: not UTF-8 text (byte {e.start})") from None
        reader = csv.reader(io.StringIO(text, newline=""))
        rows = ((reader.line_num, r) for r in reader if any(c.strip() for c in r)
                and not r[0].lstrip().startswith("#"))
        try:
            _, header = next(rows)
        except StopIteration:
            raise ValueError(f"{where}: empty, expected a header line 'time,angle'") from None
        except csv.Error as e:
            raise ValueError(f"{where}: line {reader.line_num}: {e}") from None
        names = [h.strip().lower() for h in header]
        if "time" not in names:
            raise ValueError(f"{where}: no 'time' column in the header {header!r}")
        has_rad, has_deg = "angle" in names, "angle_deg" in names
        if has_rad and has_deg:
            raise ValueError(f"{where}: both 'angle' and 'angle_deg' columns in the header, give one")
        if not (has_rad or has_deg):
            raise ValueError(f"{where}: no 'angle' (rad) or 'angle_deg' column in the header {header!r}")
        self.column = "angle" if has_rad else "angle_deg"
        it, ia = names.index("time"), names.index(self.column)
        times: list[float] = []
        angles: list[float] = []
        try:
            for line, r in rows:
                vals = []
                for col, j in (("time", it), (self.column, ia)):
                    if j >= len(r) or not r[j].strip():
                        raise ValueError(f"{where}: row {line}, column {col!r}: missing value")
                    try:
                        x = float(r[j])
                    except ValueError:
                        raise ValueError(f"{where}: row {line}, column {col!r}: {r[j].strip()!r} "
                                         "is not a number") from None
                    if not math.isfinite(x):
                        raise ValueError(f"{where}: row {line}, column {col!r}: {r[j].strip()!r} is not finite")
                    vals.append(x)
                tv, av = vals
                if tv < 0.0:
                    raise ValueError(f"{where}: row {line}, column 'time': {tv:g} is negative")
                if times and tv <= times[-1]:
                    raise ValueError(f"{where}: row {line}, column 'time': {tv:g} is not greater than "
                                     f"the previous time {times[-1]:g} (times must increase strictly)")
                times.append(tv)
                angles.append(av)
        except csv.Error as e:
            raise ValueError(f"{where}: line {reader.line_num}: {e}") from None
        if len(times) < 2:
            raise ValueError(f"{where}: needs at least 2 data rows, found {len(times)}")
        self._t = np.array(times)
        self._a = np.array(angles) if has_rad else np.deg2rad(np.array(angles))
        self.duration = float(self._t[-1])
        self.sha256 = hashlib.sha256(raw).hexdigest()
        self.name = f"csv:{self.path.name}"

    def _eval(self, t):
        return np.interp(t, self._t, self._a)

    def spec(self):
        return {"kind": self.kind, "path": str(self.path)}

    def _extra(self):
        return {"resolved_path": str(self.path.resolve()), "sha256": self.sha256, "rows": int(len(self._t)),
                "column": self.column, "time_range": [float(self._t[0]), float(self._t[-1])]}


# ----------------------------------------------------------------------------- specs

_BUILDERS: dict[str, Callable[..., Trajectory]] = {
    "test": test_trajectory,
    "constant": constant,
    "sine": sine,
    "chirp": chirp,
    "smooth_steps": smooth_steps,
    "smoothed_random": smoothed_random,
    "random": random_training,
    "stress": stress_trajectory,
    "csv": CsvTrajectory,
}
KINDS = tuple(_BUILDERS)
"""The kinds ``trajectory_from_spec`` knows."""


def trajectory_from_spec(spec: dict | str) -> Trajectory:
    """Build a trajectory from plain data (what a ROS parameter maps to):

    - a dict ``{"kind": KIND, PARAM: VALUE, ...}`` with the parameters of the builder of that
      name (``sine``, ``chirp``, ``smooth_steps``, ``smoothed_random``, ``constant``,
      ``random`` = ``random_training``, ``csv`` with ``path``, ``test`` with none), every
      parameter optional except ``csv``'s ``path`` and ``random``'s ``seed``;
    - a string: YAML or JSON text of such a mapping (``"{kind: sine, amplitude: 0.3}"``), a bare
      kind name (``"test"``, ``"sine"``: its defaults), or a path ending in ``.csv``.

    An unknown kind, an unknown or missing parameter or a bad value raises ``ValueError``
    naming the kind and the parameter. ``trajectory_from_spec(t.describe()["spec"])`` rebuilds t.
    """
    if isinstance(spec, str):
        text = spec.strip()
        if not text:
            raise ValueError("trajectory spec: empty string")
        loaded: Any = text
        if text[0] in "{" or ":" in text and not text.lower().endswith(".csv"):
            try:
                import yaml
                loaded = yaml.safe_load(text)
            except Exception as e:  # yaml.YAMLError and friends
                one_line = " ".join(str(e).split())
                raise ValueError(f"trajectory spec: cannot parse {text!r} as YAML: {one_line}") from None
        if isinstance(loaded, dict):
            spec = loaded
        elif isinstance(loaded, str) and loaded.lower().endswith(".csv"):
            spec = {"kind": "csv", "path": loaded}
        elif isinstance(loaded, str) and loaded in _BUILDERS:
            spec = {"kind": loaded}
        else:
            raise ValueError(f"trajectory spec: {text!r} is neither a known kind ({', '.join(KINDS)}), "
                             "a .csv path nor a mapping with a 'kind'")
    if not isinstance(spec, dict):
        raise ValueError(f"trajectory spec: expected a dict or a string, got {type(spec).__name__}")
    if "kind" not in spec:
        raise ValueError(f"trajectory spec: no 'kind' in {spec!r} (known kinds: {', '.join(KINDS)})")
    kind = spec["kind"]
    if not isinstance(kind, str) or kind not in _BUILDERS:
        raise ValueError(f"trajectory spec: unknown kind {kind!r} (known kinds: {', '.join(KINDS)})")
    builder = _BUILDERS[kind]
    sig = inspect.signature(builder)
    allowed = list(sig.parameters)
    params = {k: v for k, v in spec.items() if k != "kind"}
    for name in params:
        if name not in sig.parameters:
            raise ValueError(f"trajectory spec kind {kind!r}: unknown parameter {name!r} "
                             f"(allowed: {', '.join(allowed) or 'none'})")
    for name, p in sig.parameters.items():
        if p.default is inspect.Parameter.empty and name not in params:
            raise ValueError(f"trajectory spec kind {kind!r}: missing parameter {name!r}")
    if kind == "csv" and not isinstance(params["path"], (str, Path)):
        raise ValueError(f"trajectory spec kind 'csv': parameter 'path' must be a string, got {params['path']!r}")
    return builder(**params)


def preview(traj: Callable[[np.ndarray], np.ndarray], t0: float, dt: float, n: int) -> np.ndarray:
    """θʳ at t0, t0 + dt, ..., t0 + (n − 1) dt (each time computed as t0 + k·dt, no drift)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"preview: n must be a non-negative integer, got {n!r}")
    t0 = _number("preview", "t0", t0)
    dt = _number("preview", "dt", dt, lo=0.0, lo_open=True)
    return np.asarray(traj(t0 + dt * np.arange(int(n), dtype=float)), dtype=float).reshape(int(n))
