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
from typing import Sequence

import numpy as np

from finger_sim import FingerConfig, FingerSim, StepFailedError
from finger_sim.reference import random_training

VALIDATION_SEEDS = (1000, 1001, 1002, 1003, 1004, 1005)
STEPS = 400
EXCESS_FLOOR_DEG = 1e-3
"""[deg] an excess is counted as at least this (the oracle is greedy, so a controller can land a
hair under it in a saturated span; a zero would break the geometric mean)."""


def geometric_mean(values) -> float:
    """Each reference counts by its ratio, so one hard reference does not decide alone."""
    return float(math.exp(np.mean(np.log(np.maximum(values, 1e-9)))))


def errors_deg(controller, references, config: FingerConfig, sim=None, steps: int = STEPS) -> list[float]:
    """The paper's average tracking error [deg] of a controller core on each reference, in process,
    from rest; a step the simulator refuses counts as half a turn for every remaining sample."""
    sim = sim or FingerSim(config)
    dt = sim.model.config.solver.dt
    scores = []
    for reference in references:
        sim.reset()
        memory, theta, errors = controller.initial_state(), sim.observe().tip_angle, []
        for k in range(steps):
            r = float(reference(k * dt))
            errors.append(abs(theta - r))
            u, memory = controller.act(memory, theta, [r, float(reference((k + 1) * dt))])
            try:
                theta = sim.step(u).observation.tip_angle
            except StepFailedError:
                errors.extend([math.pi] * (steps - k - 1))
                break
        scores.append(math.degrees(float(np.mean(errors))))
    return scores


def fingerprint(config: FingerConfig) -> str:
    """A short hash of everything that defines the plant."""
    text = json.dumps(asdict(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def oracle_floors(config: FingerConfig, seeds: Sequence[int], steps: int = STEPS,
                  cache: Path | None = None) -> list[float]:
    """The oracle's average error [deg] on each validation reference (from ``cache`` if it has them)."""
    from finger_sim.oracle import follow

    key = f"{fingerprint(config)}/{steps}"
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
        model = FingerSim(config).model
        for s in missing:
            run = follow(model, random_training(s, duration=steps * config.solver.dt), steps)
            entry[str(s)] = float(run.error_deg.mean())
        if path:
            stored[key] = entry
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
            tmp.replace(path)
    return [float(entry[str(s)]) for s in seeds]


class ValidationObjective:
    """``score(controller)``: the geometric mean over the references of (its error - the oracle's)."""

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

    def errors(self, controller) -> list[float]:
        """The paper's average error [deg] on each reference."""
        return errors_deg(controller, self.references, self.config, self.sim, self.steps)

    def excess(self, errors: Sequence[float]) -> list[float]:
        return [max(e - f, EXCESS_FLOOR_DEG) for e, f in zip(errors, self.floors)]

    def score(self, controller) -> float:
        return geometric_mean(self.excess(self.errors(controller)))

    def describe(self) -> dict:
        return dict(objective="geometric mean over the references of (average |e| - the oracle's) [deg]",
                    validation_seeds=list(self.seeds), steps=self.steps, oracle_floors_deg=list(self.floors))
