"""The FMC found without RL: a search on the same objective and data that select the RL rows.

The class is FMC-DDPG's: k = 4 memory units, u_t = clip(u_{t-1} + b tanh(w . [e_t .. e_{t-k}]),
0, p_max) with the DDPG's increment bound b (no bias: the paper's FMC is a weighted sum of errors). The objective is the one the RL trainings are kept by
(``objective.py``): the geometric mean of the average tracking error in excess of the feasibility
oracle's on the validation references (training family, seeds 1000-1005, 400 steps from rest, in
process). Both searches start from the tuned PI written in this class and keep the best
candidate they evaluated, so what they return is the ceiling the RL should approach: the best
FMC of the class on the training family.

With ``method = "adjoint"`` (the default) the search is L-BFGS-B on the closed loop's exact
gradient through the plant (trainer.adjoint) of that very objective (``cost = "score"``; "smooth",
mean e^2 plus a chatter charge, is the earlier surrogate): the class's ceiling by gradients;
CMA-ES (``method = "cma"``, the ``cma`` package) stays as the check that needs no
gradient.

    trainer direct [--method adjoint|cma] [--cost score|smooth] [--iterations 20] [--evaluations 160] [--workers 2] [--seed 0]
        -> runs/fmc_direct/fmc_direct.yaml
"""
from __future__ import annotations

import csv
import datetime
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmc_controller import FiniteMemoryController, pi_controller, save_weights

from finger_common.settings import check_ranges

from .objective import ValidationObjective, oracle_floors
from .rl import Settings

SIGMA0 = 0.2
"""CMA-ES's initial step for the weights, in units of the PI's largest weight (each weight is scaled by it)."""
STEPS = 400
COSTS = ("score", "smooth")
"""What the gradient search descends (trainer.adjoint): the selection's own score, or the smooth cost."""

_worker: dict = {}


@dataclass(frozen=True)
class DirectSettings:
    """One direct optimisation of the FMC (CMA-ES on the validation objective, from the tuned PI)."""

    method: str = field(default="adjoint", metadata=dict(choices=("adjoint", "cma")))
    """'adjoint': L-BFGS-B on the exact gradient through the plant; 'cma': CMA-ES, no gradient."""
    cost: str = field(default="score", metadata=dict(choices=COSTS))
    """adjoint: what L-BFGS-B descends: 'score', the validation objective itself; 'smooth', mean e^2 + chatter."""
    iterations: int = field(default=20, metadata=dict(range=(1, 10**4)))
    """adjoint: L-BFGS-B iterations (each one or a few forward runs and reverse sweeps of the six references)."""
    evaluations: int = field(default=160, metadata=dict(range=(2, 10**6)))
    """cma: objective evaluations (each runs the six validation references, 400 steps each)."""
    workers: int = field(default=2, metadata=dict(range=(1, 1024)))
    """processes working in parallel: CMA-ES's candidates, or the references of each gradient."""
    seed: int = field(default=0, metadata=dict(range=(0, 2**32 - 1)))
    """CMA-ES's seed."""
    kp: float | None = field(default=None, metadata=dict(range=(0.0, 1e8), unit="Pa/rad"))
    """the start PI's kp (default: the shipped PI's)."""
    ki: float | None = field(default=None, metadata=dict(range=(0.0, 1e9), unit="Pa/(rad s)"))
    """the start PI's ki (default: the shipped PI's)."""

    def __post_init__(self):
        check_ranges(self)


def fmc_of(x: np.ndarray, scale: float, settings: Settings, p_max: float) -> FiniteMemoryController:
    """The candidate: x the weights times ``scale`` [Pa/rad of error per unit bound]."""
    bound = settings.action_bound
    weights = tuple(float(v) * scale / bound for v in x)
    return FiniteMemoryController(weights, 0.0, "tanh", bound, p_max)


def _init(settings: Settings, floors: list[float]) -> None:
    config = settings.config()
    _worker.update(settings=settings, config=config,
                   objective=ValidationObjective(config, settings.validation_seeds, STEPS, floors=floors))


def _score(x: np.ndarray, scale: float) -> float:
    w = _worker
    return w["objective"].score(fmc_of(x, scale, w["settings"], w["config"].limits.p_max))


def shipped_pi_gains() -> tuple[float, float]:
    """(kp, ki) of the shipped PI (finger_bringup's config/pi_controller.yaml)."""
    import yaml

    from finger_common.paths import config_dir

    gains = yaml.safe_load((config_dir() / "pi_controller.yaml").read_text())["/**"]["ros__parameters"]
    return float(gains["kp"]), float(gains["ki"])


def start_point(kp: float, ki: float, settings: Settings, dt: float) -> tuple[np.ndarray, float]:
    """The tuned PI as a point of the search (tanh FMC, k memory units) and the weight scale."""
    pi = pi_controller(kp, ki, dt)
    taps = list(pi.weights) + [0.0] * (settings.memory_units + 1 - len(pi.weights))
    scale = max(abs(v) for v in taps)
    return np.array([v / scale for v in taps]), scale


def cma_search(x0, start_score: float, score_all, evaluations: int, seed: int, on_generation=None):
    """CMA-ES from ``x0`` (whose score, ``start_score``, counts as one evaluation) within
    ``evaluations`` scorings: ``score_all(xs)`` scores a generation (a non-finite score counts as
    1e3); the last generation is cut to the budget and, cut, not told. ``on_generation(done, best,
    scores)`` after each. Returns (the best x, its score, the evaluations done)."""
    import cma

    es = cma.CMAEvolutionStrategy(x0, SIGMA0, {"seed": seed + 1, "verbose": -9, "maxfevals": evaluations})
    best_x, best, done = x0, start_score, 1
    while not es.stop() and done < evaluations:
        xs = es.ask()[:evaluations - done]
        scores = [s if math.isfinite(s) else 1e3 for s in score_all(xs)]
        if len(xs) == es.popsize:
            es.tell(xs, scores)
        done += len(xs)
        i = int(np.argmin(scores))
        if scores[i] < best:
            best_x, best = np.asarray(xs[i]), scores[i]
        if on_generation:
            on_generation(done, best, scores)
    return best_x, best, done


def optimise(kp: float, ki: float, evaluations: int = 160, workers: int = 2, seed: int = 0,
             settings: Settings | None = None, progress=None, floors=None, cache: Path | None = None) -> dict:
    """CMA-ES from the PI; returns the best controller, its score, the PI's, and the history."""
    if evaluations < 2:
        raise ValueError(f"evaluations must be >= 2, got {evaluations}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    settings = settings or Settings(kind="fmc", algorithm="ddpg")
    config = settings.config()
    x0, scale = start_point(kp, ki, settings, config.solver.dt)
    if floors is None:
        floors = oracle_floors(config, settings.validation_seeds, STEPS, cache)
    t0 = time.perf_counter()
    history = []

    def record(done: int, best: float, scores: list[float]) -> None:
        history.append(dict(generation=len(history) + 1, evaluations=done, best_deg=best,
                            generation_best_deg=min(scores), generation_median_deg=float(np.median(scores)),
                            wall_time_s=round(time.perf_counter() - t0, 2)))
        if progress:
            progress(history[-1])

    with ProcessPoolExecutor(max_workers=workers, initializer=_init, initargs=(settings, list(floors))) as pool:
        start_score = pool.submit(_score, x0, scale).result()
        best_x, best, done = cma_search(x0, start_score, lambda xs: list(pool.map(_score, xs, [scale] * len(xs))),
                                        evaluations, seed, record)
    controller = fmc_of(best_x, scale, settings, config.limits.p_max)
    return dict(controller=controller, validation_excess_deg=best, start_validation_excess_deg=start_score, history=history,
                evaluations=done, samples=done * len(settings.validation_seeds) * STEPS,
                wall_time_s=round(time.perf_counter() - t0, 2), seed=seed, scale=scale, dt=config.solver.dt,
                validation_seeds=list(settings.validation_seeds))


def _start_gradient_worker(config, seeds) -> None:
    from finger_sim import FingerSim
    from finger_sim.reference import random_training

    _worker.update(sim=FingerSim(config),
                   references=[random_training(s, duration=STEPS * config.solver.dt) for s in seeds])


def _reference_gradient(sim, references, job):
    """One reference's gradient job (taps, scale, index, cost): its ScoreParts (cost 'score') or its
    smooth (J, dJ/dw); None where the finger refused the candidate."""
    from .adjoint import mean_cost_and_gradient, references_score_parts

    taps, scale, index, cost = job
    if cost == "score":
        parts = references_score_parts(sim, taps, scale, [references[index]], STEPS)
        return None if parts is None else parts[0]
    return mean_cost_and_gradient(sim, taps, scale, [references[index]], STEPS)


def _gradient_in_worker(job):
    return _reference_gradient(_worker["sim"], _worker["references"], job)


def optimise_by_gradient(kp: float, ki: float, iterations: int = 20, settings: Settings | None = None,
                         progress=None, floors=None, cache: Path | None = None, workers: int = 1,
                         cost: str = "score") -> dict:
    """L-BFGS-B on the closed loop's exact gradient (trainer.adjoint) from the PI; the result as optimise's.
    ``cost`` 'score' descends the validation objective itself (so the search and the selection agree),
    'smooth' the smooth cost. ``workers`` > 1 spreads the references of each gradient over that many
    processes (the same sums in the same order: the same search)."""
    import multiprocessing

    from finger_sim import FingerSim

    from .adjoint import descend, score_and_gradient

    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    if cost not in COSTS:
        raise ValueError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")
    settings = settings or Settings(kind="fmc", algorithm="ddpg")
    config = settings.config()
    x0, scale = start_point(kp, ki, settings, config.solver.dt)
    if floors is None:
        floors = oracle_floors(config, settings.validation_seeds, STEPS, cache)
    objective = ValidationObjective(config, settings.validation_seeds, STEPS, floors=floors)
    t0 = time.perf_counter()
    start = fmc_of(x0, scale, settings, config.limits.p_max)
    start_score = objective.score(start)
    bound, n = settings.action_bound, len(objective.references)

    def evaluator(mapper, one):
        def evaluate(taps):  # one reference per job, combined in their order: the same for any workers
            parts = list(mapper(one, [(taps, bound, i, cost) for i in range(n)]))
            if any(part is None for part in parts):
                return None
            if cost == "score":
                return score_and_gradient(parts, objective.floors)
            return sum(c for c, _ in parts) / n, sum(g for _, g in parts) / n
        return evaluate

    if workers == 1:
        sim = FingerSim(config)
        found = descend(evaluator(map, lambda job: _reference_gradient(sim, objective.references, job)),
                        start.weights, iterations, progress)
    else:
        with ProcessPoolExecutor(max_workers=min(workers, n), mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_start_gradient_worker,
                                 initargs=(config, list(settings.validation_seeds))) as pool:
            found = descend(evaluator(pool.map, _gradient_in_worker), start.weights, iterations, progress)
    controller = FiniteMemoryController(tuple(found["taps"]), 0.0, "tanh", settings.action_bound, config.limits.p_max)
    score = objective.score(controller)
    if not score <= start_score:  # the smooth cost and the selection score disagree: keep what the score prefers
        controller, score = start, start_score
    history = [dict(evaluation=h["evaluation"], cost=h["cost"]) for h in found["history"]]
    return dict(controller=controller, validation_excess_deg=score, start_validation_excess_deg=start_score,
                history=history, evaluations=found["evaluations"],
                samples=(found["evaluations"] + 2) * len(settings.validation_seeds) * STEPS,
                wall_time_s=round(time.perf_counter() - t0, 2), seed=0, scale=scale, dt=config.solver.dt,
                validation_seeds=list(settings.validation_seeds), method="adjoint", cost_function=cost,
                cost=found["cost"], start_cost=found["start_cost"], message=found["message"])


def write_direct(result: dict, folder: Path, name: str = "fmc_direct") -> dict[str, Path]:
    """<name>.yaml (fmc_weights/1 with its provenance) and curve.csv (the search's progress)."""
    import cma

    folder.mkdir(parents=True, exist_ok=True)
    descended = ("the validation objective itself" if result.get("cost_function") == "score"
                 else "mean e^2 + chatter")
    method = (f"L-BFGS-B (scipy) on the closed loop's exact gradient through the plant ({descended}), "
              "scored by the validation objective, from the tuned PI" if result.get("method") == "adjoint" else
              f"CMA-ES (cma {cma.__version__}) on the validation objective, from the tuned PI")
    provenance = dict(algorithm=method,
                      validation_excess_deg=result["validation_excess_deg"], start_validation_excess_deg=result["start_validation_excess_deg"],
                      validation_seeds=result["validation_seeds"], evaluations=result["evaluations"],
                      training_samples=result["samples"], wall_time_s=result["wall_time_s"], seed=result["seed"],
                      sigma0=SIGMA0, date=datetime.date.today().isoformat())
    weights = save_weights(folder / f"{name}.yaml", result["controller"], result["dt"], provenance)
    curve = folder / "curve.csv"
    with curve.open("w", newline="") as f:
        fields = list(result["history"][0]) if result["history"] else ["evaluations"]
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(result["history"])
    return dict(weights=weights, curve=curve)
