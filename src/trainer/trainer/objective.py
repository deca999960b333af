"""The one objective every trained row is selected by: the error a controller adds to the oracle's.

The validation references are drawn from the training family (``random_training(seed)``, seeds
1000-1005, 400 steps from rest, never a test trajectory). Much of them is beyond this finger:
measured with the feasibility oracle (``finger_sim.oracle``), seed 1001 asks for angles above what
25 kPa reaches for 255 of its 400 steps, and the starts from rest at references up to 80 deg away
are out of reach for every controller. Scored by the plain average error, those spans decide the
ranking (the oracle itself scores 0.11-6.2 deg there). So each reference is scored by its
**excess**: the controller's average |e| minus the oracle's on the same reference (the part of the
error the controller, not the finger, is responsible for), and the references are combined by the
geometric mean so that no single one decides alone.

Selection runs under the set-up of training and of `test`: each reference is blended in from the
resting finger's angle over the first second (``envs.blend_in``), as in every training episode.
It charges for chatter: each reference's score adds ``CHATTER_DEG_PER_KPA`` times the RMS pressure
step after the first second (``rms_step_kpa``), so a loop at the edge of stability, whose pressure
rings from step to step, does not win on a hair of tracking error.

The oracle's floors depend only on the plant and the references; they cost about 6 s per
reference, so they are computed once and kept in ``<cache>/oracle_floors.json`` keyed by the
plant's fingerprint.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from finger_sim import FingerConfig, FingerSim, StepFailedError
from finger_sim.reference import random_training

from .envs import RAMP_IN, blend_in

VALIDATION_SEEDS = (1000, 1001, 1002, 1003, 1004, 1005)
STEPS = 400
EXCESS_FLOOR_DEG = 1e-3
"""[deg] an excess is counted as at least this (the oracle is greedy, so a controller can land a
hair under it in a saturated span; a zero would break the geometric mean)."""
CHATTER_DEG_PER_KPA = 0.1
"""[deg per kPa] what one kPa of RMS pressure step costs in a reference's score, against its excess error.
On the physical finger (validation reference 1000, ramped in), the PI at kp = 4 000 Pa/rad rings at
0.34 kPa RMS (0.37 deg) against 0.06 kPa at 2 000 (0.12 deg): the ringing costs 0.03 deg, a
non-ringing loop 0.006-0.012 (benchmarks/ablate_fmc.py --chatter)."""
SETTLE_S = 1.0
"""[s] the RMS pressure step is taken after this (the start's transient is the steps a loop must take)."""


def geometric_mean(values) -> float:
    """Each reference counts by its ratio, so one hard reference does not decide alone."""
    return float(math.exp(np.mean(np.log(np.maximum(values, 1e-9)))))


class _Loop:
    """One reference's closed loop, a step at a time (so that several can run side by side)."""

    def __init__(self, controller, reference, sim, steps: int, ramp_in: float):
        self.controller, self.sim, self.steps = controller, sim, steps
        self.dt = sim.model.config.solver.dt
        sim.reset()
        self.memory, self.theta, self.errors, self.pressures = controller.initial_state(), sim.observe().tip_angle, [], [0.0]
        self.target = blend_in(reference, self.theta, ramp_in) if ramp_in > 0 else reference
        self.k = 0

    @property
    def done(self) -> bool:
        return len(self.errors) >= self.steps

    def advance(self) -> None:
        """One control period; a step the simulator refuses counts as half a turn for every remaining sample."""
        r = float(self.target(self.k * self.dt))
        self.errors.append(abs(self.theta - r))
        u, self.memory = self.controller.act(self.memory, self.theta, [r, float(self.target((self.k + 1) * self.dt))])
        self.pressures.append(u)
        self.k += 1
        try:
            self.theta = self.sim.step(u).observation.tip_angle
        except StepFailedError:
            self.errors.extend([math.pi] * (self.steps - len(self.errors)))

    def result(self, settle: int) -> tuple[float, float]:
        return math.degrees(float(np.mean(self.errors))), rms_step_kpa(self.pressures, settle)

    def lower_bound(self, settle: int) -> tuple[float, float]:
        """What this loop's (average error [deg], RMS step [kPa]) can no longer come below, whatever its
        remaining steps: the sums so far over the whole run's counts (every term is >= 0)."""
        steps = np.diff(np.asarray(self.pressures, float))[settle:]
        count = self.steps - settle
        chatter = float(np.sqrt(np.sum(steps ** 2) / count)) / 1e3 if count > 0 else 0.0
        return math.degrees(float(np.sum(self.errors)) / self.steps), chatter


def closed_loop(controller, references, config: FingerConfig, sim=None, steps: int = STEPS,
                ramp_in: float = RAMP_IN) -> tuple[list[float], list[float]]:
    """(the paper's average tracking error [deg], the RMS pressure step after SETTLE_S [kPa]) of a
    controller core on each reference, in process, from rest, the reference blended in over
    ``ramp_in`` s; a step the simulator refuses counts as half a turn for every remaining sample."""
    sim = sim or FingerSim(config)
    settle = int(round(SETTLE_S / sim.model.config.solver.dt))
    scores, chatter = [], []
    for reference in references:
        loop = _Loop(controller, reference, sim, steps, ramp_in)
        while not loop.done:
            loop.advance()
        error, rms = loop.result(settle)
        scores.append(error)
        chatter.append(rms)
    return scores, chatter


def rms_step_kpa(pressures, skip: int = 0) -> float:
    """[kPa] the RMS of the pressure's steps u_t - u_{t-1} after the first ``skip`` of them."""
    steps = np.diff(np.asarray(pressures, float))[skip:]
    return float(np.sqrt(np.mean(steps ** 2))) / 1e3 if len(steps) else 0.0


def errors_deg(controller, references, config: FingerConfig, sim=None, steps: int = STEPS,
               ramp_in: float = RAMP_IN) -> list[float]:
    """The paper's average tracking error [deg] on each reference (closed_loop)."""
    return closed_loop(controller, references, config, sim, steps, ramp_in)[0]


def fingerprint(config: FingerConfig) -> str:
    """A short hash of everything that defines the plant."""
    text = json.dumps(asdict(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def oracle_floors(config: FingerConfig, seeds: Sequence[int], steps: int = STEPS,
                  cache: Path | None = None) -> list[float]:
    """The oracle's average error [deg] on each validation reference (from ``cache`` if it has them)."""
    from finger_sim.oracle import follow

    key = f"{fingerprint(config)}/{steps}/ramp{RAMP_IN:g}"
    path = Path(cache) / "oracle_floors.json" if cache else None
    stored: dict = {}
    if path and path.is_file():
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError):
            stored = {}  # a damaged cache is recomputed, never trusted
    entry = stored.get(key, {}) if isinstance(stored.get(key), dict) else {}
    missing = [s for s in seeds if str(s) not in entry]
    if missing:
        sim = FingerSim(config)
        rest = sim.observe().tip_angle
        for s in missing:
            reference = blend_in(random_training(s, duration=steps * config.solver.dt), rest)
            run = follow(sim.model, reference, steps)
            entry[str(s)] = float(run.error_deg.mean())
        if path:
            stored[key] = entry
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
            tmp.replace(path)
    return [float(entry[str(s)]) for s in seeds]


class Evaluation(NamedTuple):
    """One controller on the validation references, per reference."""

    errors: list[float]
    """[deg] the paper's average error."""
    chatter: list[float]
    """[kPa] the RMS pressure step after the first second."""
    excess: list[float]
    """[deg] the error in excess of the oracle's, plus the chatter charge."""
    stopped_after: int | None = None
    """None for a whole evaluation; else the steps each reference ran before its score could no longer
    come below the one to beat (``ValidationObjective.evaluate``): every figure above is then a lower bound."""

    @property
    def score(self) -> float:
        """[deg] the objective: the geometric mean of the excess (a lower bound when ``stopped_after``)."""
        return geometric_mean(self.excess)


BOUND_MARGIN = 1e-9
"""A run is stopped only once its bound exceeds the score to beat by this share, so that rounding in
the running sums never stops a run that would have tied or won."""


class ValidationObjective:
    """``score(controller)``: the geometric mean over the references of (its error - the oracle's +
    the chatter charge). ``samples`` counts the plant steps it has run (every sample counts)."""

    def __init__(self, config: FingerConfig | None = None, seeds: Sequence[int] = VALIDATION_SEEDS,
                 steps: int = STEPS, cache: Path | None = None, floors: Sequence[float] | None = None):
        self.config = config or FingerConfig()
        self.seeds, self.steps = tuple(int(s) for s in seeds), int(steps)
        if not self.seeds:
            raise ValueError("the validation objective needs at least one reference seed")
        self.references = [random_training(s, duration=self.steps * self.config.solver.dt) for s in self.seeds]
        self.floors = list(floors) if floors is not None else oracle_floors(self.config, self.seeds, self.steps, cache)
        if len(self.floors) != len(self.seeds):
            raise ValueError(f"{len(self.floors)} oracle floors for {len(self.seeds)} references")
        self.sim = FingerSim(self.config)
        self._side_by_side: list[FingerSim] = []
        self.samples = 0

    def evaluate(self, controller, beat: float | None = None) -> Evaluation:
        """The controller's closed loop on every reference, and what the objective makes of it.

        With ``beat`` (a score to beat), the references run side by side, one plant each, and the
        evaluation stops as soon as the score's lower bound from the sums so far exceeds ``beat``: a
        gain pair whose loop rings or diverges is known to lose after a fraction of its steps, which
        are the plant's slowest. A whole evaluation gives the same figures either way, bit for bit."""
        if beat is None:
            errors, chatter = closed_loop(controller, self.references, self.config, self.sim, self.steps)
            self.samples += len(self.references) * self.steps
            return Evaluation(errors, chatter, self.excess(errors, chatter))
        while len(self._side_by_side) < len(self.references):
            self._side_by_side.append(FingerSim(self.config))
        settle = int(round(SETTLE_S / self.config.solver.dt))
        loops = [_Loop(controller, r, sim, self.steps, RAMP_IN) for r, sim in zip(self.references, self._side_by_side)]
        stopped_after = None
        for k in range(1, self.steps + 1):
            for loop in loops:
                if not loop.done:
                    loop.advance()
                    self.samples += 1
            if k < self.steps:
                errors, chatter = zip(*(loop.lower_bound(settle) for loop in loops))
                if geometric_mean(self.excess(errors, chatter)) > beat * (1 + BOUND_MARGIN):
                    stopped_after = k
                    break
        figures = [loop.lower_bound(settle) if stopped_after else loop.result(settle) for loop in loops]
        errors, chatter = (list(x) for x in zip(*figures))
        return Evaluation(errors, chatter, self.excess(errors, chatter), stopped_after)

    def excess(self, errors: Sequence[float], chatter: Sequence[float] | None = None) -> list[float]:
        """Per reference: the error in excess of the oracle's, plus the chatter charge where given."""
        chatter = [0.0] * len(errors) if chatter is None else chatter
        return [max(e - f, EXCESS_FLOOR_DEG) + CHATTER_DEG_PER_KPA * c for e, f, c in zip(errors, self.floors, chatter)]

    def score(self, controller) -> float:
        return self.evaluate(controller).score

    def describe(self) -> dict:
        return dict(objective="geometric mean over the references of (average |e| - the oracle's + "
                              f"{CHATTER_DEG_PER_KPA:g} deg/kPa x RMS pressure step after {SETTLE_S:g} s) [deg], "
                              f"references blended in from rest over {RAMP_IN:g} s",
                    validation_seeds=list(self.seeds), steps=self.steps, oracle_floors_deg=list(self.floors),
                    chatter_deg_per_kpa=CHATTER_DEG_PER_KPA, ramp_in_s=RAMP_IN, samples=self.samples)
