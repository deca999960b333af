"""PI tuning: a grid search of the incremental PI's gains on the objective the learned rows are kept by.

The closed loop runs in process (simulator core, no DDS), 400 steps from rest on the validation
references of the training family (``objective.VALIDATION_SEEDS``, never the test trajectory); the
score is ``objective.ValidationObjective``'s: the geometric mean of the average error in excess of
the feasibility oracle's plus the chatter charge (RMS pressure step), in degrees: a gain at the
edge of stability rings and loses. The grid is logarithmic (factor 2) and
centred on gains that keep the loop stable on the default finger; the best pair is written as
an ``fmc_weights/1`` file (the PI is the linear FMC w = [-(kp + ki dt), kp]) and as the
``pi_controller`` node's params file.

Most of the grid's pairs ring or diverge on this finger, and those are the plant's slowest runs
(contact made and broken every period). So each pair's references run side by side and a pair
stops as soon as its score's lower bound passes the best whole score so far
(``ValidationObjective.evaluate(beat=)``): its row then holds that bound and the steps it ran. The
choice, and every figure of a pair that could win, are those of the whole grid.
"""
from __future__ import annotations

import datetime
import itertools
import math
import time
from pathlib import Path

import yaml

from finger_sim import FingerConfig
from fmc_controller import pi_controller, save_weights

from .objective import VALIDATION_SEEDS, ValidationObjective, geometric_mean

KP = (1e3, 2e3, 4e3, 8e3, 1.6e4, 3.2e4)
KI = (3.2e5, 6.4e5, 1.28e6, 2.56e6, 5.12e6, 1.024e7)


def tune_pi(kp_grid=KP, ki_grid=KI, seeds=VALIDATION_SEEDS, config: FingerConfig | None = None, progress=None,
            cache: Path | None = None, floors=None, workers: int = 1, stop_losing: bool = True) -> dict:
    """Every (kp, ki) of the grid scored; returns the best and the table. ``workers`` > 1 scores
    the pairs in that many processes (the choice is the same as with one: the plant is deterministic
    and the oracle's floors are computed once, here). ``stop_losing=False`` runs every pair whole
    (a table of every pair's score, at several times the cost)."""
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    objective = ValidationObjective(config or FingerConfig(), seeds, cache=cache, floors=floors)
    cfg = objective.config
    t0 = time.perf_counter()
    pairs = list(itertools.product(kp_grid, ki_grid))
    if workers == 1:
        table, best = [], math.inf
        for i, (kp, ki) in enumerate(pairs):
            table.append(_score(objective, kp, ki, best if stop_losing else math.inf))
            if table[-1]["stopped_after_steps"] is None:
                best = min(best, table[-1]["validation_excess_deg"])
            if progress:
                progress(i + 1, len(pairs))
        samples = objective.samples
    else:
        table, samples = _score_in_processes(cfg, list(seeds), objective.floors, pairs, workers, progress, stop_losing)
    whole = [row for row in table if row["stopped_after_steps"] is None]
    best = min(whole, key=lambda row: row["validation_excess_deg"])
    return dict(best=best, table=table, seeds=list(seeds), wall_time_s=round(time.perf_counter() - t0, 2),
                evaluations=len(pairs), stopped=len(table) - len(whole), samples=samples, dt=cfg.solver.dt,
                p_max=cfg.limits.p_max, objective=objective.describe(), workers=workers)


def _score(objective: ValidationObjective, kp: float, ki: float, beat: float) -> dict:
    """One pair's row of the table; stopped once it cannot beat ``beat`` (its figures then lower bounds)."""
    cfg = objective.config
    e = objective.evaluate(pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max),
                           beat=beat if math.isfinite(beat) else None)
    return dict(kp=kp, ki=ki, validation_excess_deg=e.score, validation_error_deg=geometric_mean(e.errors),
                rms_step_kpa=geometric_mean(e.chatter), stopped_after_steps=e.stopped_after)


_worker_objective: ValidationObjective | None = None
_worker_best = None


_worker_stops = True


def _start_worker(config, seeds, floors, best, stop_losing) -> None:
    global _worker_objective, _worker_best, _worker_stops
    _worker_objective, _worker_best = ValidationObjective(config, seeds, floors=floors), best
    _worker_stops = stop_losing


def _score_in_worker(pair) -> tuple[dict, int]:
    before = _worker_objective.samples
    row = _score(_worker_objective, *pair, _worker_best.value if _worker_stops else math.inf)
    if row["stopped_after_steps"] is None:
        with _worker_best.get_lock():
            _worker_best.value = min(_worker_best.value, row["validation_excess_deg"])
    return row, _worker_objective.samples - before


def _score_in_processes(config, seeds, floors, pairs, workers, progress, stop_losing) -> tuple[list[dict], int]:
    """The pairs scored by ``workers`` spawned processes, each with its own plants, sharing the best
    whole score so far; rows in grid order, and the plant steps run. Which losing pairs stop, and
    where, depends on the order the pairs finish in; the choice does not."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    best = context.Value("d", math.inf)
    rows: list = [None] * len(pairs)
    samples = 0
    with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                             initializer=_start_worker, initargs=(config, seeds, floors, best, stop_losing)) as pool:
        futures = {pool.submit(_score_in_worker, pair): i for i, pair in enumerate(pairs)}
        for done, future in enumerate(as_completed(futures), 1):
            rows[futures[future]], steps = future.result()
            samples += steps
            if progress:
                progress(done, len(pairs))
    return rows, samples


def write_pi(result: dict, folder: Path) -> dict[str, Path]:
    """pi.yaml (fmc_weights/1) and pi_controller.yaml (the node's params file)."""
    folder.mkdir(parents=True, exist_ok=True)
    kp, ki = result["best"]["kp"], result["best"]["ki"]
    provenance = dict(algorithm="PI, grid search on the validation objective (trainer.pi_tuning)",
                      kp=kp, ki=ki, seeds=result["seeds"], training_samples=result["samples"],
                      evaluations=result["evaluations"], wall_time_s=result["wall_time_s"],
                      score_deg=result["best"]["validation_excess_deg"], date=datetime.date.today().isoformat())
    weights = save_weights(folder / "pi.yaml", pi_controller(kp, ki, result["dt"], result["p_max"]), result["dt"],
                           provenance)
    params = folder / "pi_controller.yaml"
    header = (f"# Incremental PI (an FMC with two taps), written by `trainer pi` on {provenance['date']}:\n"
              f"# grid search of {result['evaluations']} (kp, ki) pairs, in-process closed loop, 400 steps on\n"
              f"# random_training(seed) for seeds {', '.join(map(str, result['seeds']))} (never the test trajectory):\n"
              f"# best kp = {kp:g} Pa/rad, ki = {ki:g} Pa/(rad s), {provenance['score_deg']:.4f} deg of error\n"
              f"# in excess of the feasibility oracle's there (geometric mean over the references).\n")
    params.write_text(header + yaml.safe_dump(
        {"/**": {"ros__parameters": {"use_sim_time": True, "kp": float(kp), "ki": float(ki),
                                        "dt": float(result["dt"]), "p_max": float(result["p_max"])}}}, sort_keys=False))
    return dict(weights=weights, params=params)


def read_pi_gains(path, dt: float, p_max: float, plant: str) -> tuple[float, float]:
    """(kp, ki) of a PI file: the ``pi_controller`` node's params file or a ``pi.yaml`` (fmc_weights/1)
    written by ``write_pi``. ValueError (one line, the file and the field) for anything else, or for a
    PI made for another plant (its dt or p_max differ from this plant's)."""
    from finger_common.files import InputFileError, read_text

    where = str(path)
    try:
        data = yaml.safe_load(read_text(Path(path), what="PI file"))
    except InputFileError as exc:
        raise ValueError(str(exc)) from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{where}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if isinstance(data, dict) and isinstance(data.get("/**"), dict):  # a node's params file
        params = (data["/**"].get("ros__parameters") or {})
    elif isinstance(data, dict) and data.get("schema") == "fmc_weights/1":
        params = dict(data.get("provenance") or {}, dt=data.get("dt"), p_max=data.get("p_max"))
    else:
        raise ValueError(f"{where}: not a PI file (a pi_controller params file or a pi.yaml from `trainer pi`)")
    values = {}
    for key in ("kp", "ki", "dt", "p_max"):
        v = params.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v == v or abs(v) == float("inf"):
            raise ValueError(f"{where}: {key} must be a number, got {v!r}")
        values[key] = float(v)
    if abs(values["dt"] - dt) > 1e-12 or abs(values["p_max"] - p_max) > 1e-9:
        raise ValueError(f"{where}: a PI for another plant (dt {values['dt']:g} s, p_max {values['p_max']:g} Pa; "
                         f"the {plant} plant has dt {dt:g} s, p_max {p_max:g} Pa)")
    return values["kp"], values["ki"]
