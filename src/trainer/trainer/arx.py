"""The model-based baseline of the paper's 400-sample claim: an ARX model fitted to the same 400
samples an FMC-DDPG training sees first, then the FMC of the same class tuned on that model alone.

The samples are those of the training's first episode: the actor initialised from the tuned PI
(``actor_init = "pi"``), the training's Gaussian exploration noise on its increments
(``exploration_sigma`` of ``action_bound``), a reference of the training family blended in from
rest, the physical plant in process. (An FMC-DDPG's actor is not updated before ``actor_delay``
samples, so after 400 samples the RL row *is* that PI; what a model fitted to the same data buys
is this module's question.)

The model is linear in the tip angle and the pressure:

    theta_{k+1} = a_1 theta_k + ... + a_na theta_{k+1-na} + b_1 u_k + ... + b_nb u_{k+1-nb} + c

fitted by least squares; ``ArxPlant`` steps it behind the simulator's interface, so the very
closed loop that scores every row (``objective.closed_loop``) runs on it. The FMC (tanh, k memory
units, the DDPG's increment bound, no bias) is then tuned by CMA-ES from the PI on the model
only: the mean tracking error over training references plus the objective's chatter charge. The
plant is used for the 400 samples and nothing else. ``robust`` scores each candidate by the worst
of four models of other orders fitted to the same samples, a common guard against a search that
exploits one model's errors.

    trainer arx [--samples 400] [--na 2] [--nb 2] [--robust] [--evaluations 300] [--seed 0]
        -> runs/fmc_arx/fmc_arx.yaml, runs/fmc_arx/arx.json
"""
from __future__ import annotations

import datetime
import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from finger_common.settings import check_ranges
from finger_sim.config import PLANTS

from .objective import CHATTER_DEG_PER_KPA, closed_loop

MODEL_REFERENCES = 8
"""Training-family references the FMC is tuned on, on the model (seeds below the validation ones)."""
ROBUST_ORDERS = ((1, 1), (2, 2), (3, 3), (2, 4))
"""(na, nb) of the models a robust search is scored on, each fitted to the same samples: the worst counts."""


@dataclass(frozen=True)
class ArxSettings:
    """One model-based FMC: the samples it is fitted to, the model's orders and the search on it."""

    samples: int = field(default=400, metadata=dict(range=(20, 10**6), unit="plant steps"))
    """plant steps collected (the claim's 400)."""
    na: int = field(default=2, metadata=dict(range=(1, 20)))
    """past tip angles in the model."""
    nb: int = field(default=2, metadata=dict(range=(1, 20)))
    """past pressures in the model."""
    evaluations: int = field(default=300, metadata=dict(range=(2, 10**6)))
    """CMA-ES evaluations of the closed loop on the model (each: MODEL_REFERENCES references of 400 steps)."""
    seed: int = field(default=0, metadata=dict(range=(0, 2**31 - 1)))
    """the collection's reference and noise, and CMA-ES's seed."""
    plant: str = field(default="physical", metadata=dict(choices=PLANTS))
    """the plant the samples come from and the result is scored on ('linear': the toy, for tests)."""
    robust: bool = False
    """score each candidate by the worst of the ROBUST_ORDERS models fitted to the samples (na and nb unused)."""

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ArxModel:
    a: tuple[float, ...]
    """on theta_k ... theta_{k+1-na}."""
    b: tuple[float, ...]
    """[rad/Pa] on u_k ... u_{k+1-nb}."""
    c: float
    """[rad]"""
    dt: float
    rest: float
    """[rad] the tip angle at rest, zero pressure (the model's start)."""

    def poles(self) -> np.ndarray:
        return np.roots([1.0] + [-v for v in self.a])

    def static_gain(self) -> float:
        """[rad/Pa] the steady angle per pressure."""
        return sum(self.b) / (1.0 - sum(self.a))


def collect(settings, samples: int, seed: int, config=None):
    """(theta [rad], u [Pa]) of ``samples`` plant steps: the PI-initialised actor with the
    training's exploration noise on a training reference, blended in from rest; theta has one
    more entry than u (theta[k + 1] follows u[k])."""
    from finger_sim import FingerSim
    from finger_sim.reference import random_training

    from .direct import fmc_of, shipped_pi_gains, start_point
    from .envs import blend_in

    config = config or settings.config()
    dt, p_max = config.solver.dt, config.limits.p_max
    x0, scale = start_point(*shipped_pi_gains(), settings, dt)
    actor = fmc_of(x0, scale, settings, p_max)
    rng = np.random.default_rng(seed)
    sim = FingerSim(config)
    sim.reset()
    theta = [sim.observe().tip_angle]
    reference = blend_in(random_training(int(rng.integers(2**31 - 1)), duration=samples * dt), theta[0])
    errors, u, pressures = [0.0] * (actor.memory_units + 1), 0.0, []
    for k in range(samples):
        errors = [theta[-1] - float(reference(k * dt))] + errors[:-1]
        noise = settings.exploration_sigma * settings.action_bound * float(rng.standard_normal())
        u = min(max(u + actor.increment(errors) + noise, 0.0), p_max)
        pressures.append(u)
        theta.append(sim.step(u).observation.tip_angle)
    return np.array(theta), np.array(pressures)


def fit(theta: np.ndarray, u: np.ndarray, na: int, nb: int, dt: float) -> tuple[ArxModel, dict]:
    """Least squares on every step with its whole past in the data; (the model, its fit figures)."""
    n = len(u)
    if len(theta) != n + 1:
        raise ValueError(f"theta needs one more sample than u ({n + 1}), got {len(theta)}")
    start = max(na, nb) - 1
    if n - start < na + nb + 1:
        raise ValueError(f"{n} samples cannot fit {na + nb + 1} parameters (na {na}, nb {nb})")
    rows = [[theta[k - i] for i in range(na)] + [u[k - j] for j in range(nb)] + [1.0] for k in range(start, n)]
    A, y = np.array(rows), theta[start + 1:]
    scale = np.r_[np.ones(na), np.full(nb, 1e-4), 1.0]  # pressures in 10 kPa: a conditioned system
    p, *_ = np.linalg.lstsq(A * scale, y, rcond=None)
    p = p * scale
    model = ArxModel(tuple(map(float, p[:na])), tuple(map(float, p[na:na + nb])), float(p[-1]), dt, float(theta[0]))
    one_step = A @ p - y
    free = simulate(model, u)
    return model, dict(one_step_rms_deg=math.degrees(float(np.sqrt(np.mean(one_step ** 2)))),
                       free_run_mean_abs_deg=math.degrees(float(np.mean(np.abs(free - theta)))),
                       poles=[complex(z).__abs__() for z in model.poles()], static_gain_deg_per_kpa=math.degrees(
                           model.static_gain()) * 1e3)


def simulate(model: ArxModel, u: np.ndarray) -> np.ndarray:
    """The model's tip angles under a pressure history from rest (scipy.signal.lfilter: an
    independent path from ArxPlant's stepping); theta[0] the rest angle, theta[k + 1] after u[k]."""
    from scipy.signal import lfilter, lfiltic

    a = np.r_[1.0, -np.asarray(model.a)]
    b = np.asarray(model.b)
    # in deviations x from rest the constant becomes an input offset d (u + d drives the filter);
    # before the start x = 0 and u = 0, so the past inputs are d
    gain = sum(model.b)
    d = (model.c - (1.0 - sum(model.a)) * model.rest) / gain if gain else 0.0
    drive = np.asarray(u, float) + d
    zi = lfiltic(b, a, np.zeros(len(model.a)), np.full(max(len(b) - 1, 0), d))
    x = lfilter(b, a, drive, zi=zi)[0] if len(drive) else np.array([])
    return model.rest + np.r_[0.0, x]


class ArxPlant:
    """An ArxModel behind the simulator's interface (reset, observe, step, model.config.solver.dt),
    so that objective.closed_loop runs on it."""

    def __init__(self, model: ArxModel, p_max: float):
        self.arx, self.p_max = model, p_max
        self.model = SimpleNamespace(config=SimpleNamespace(solver=SimpleNamespace(dt=model.dt)))
        self.reset()

    def reset(self) -> None:
        self.thetas = [self.arx.rest] * len(self.arx.a)
        self.pressures = [0.0] * len(self.arx.b)

    def observe(self):
        return SimpleNamespace(tip_angle=self.thetas[0])

    def step(self, u: float):
        u = min(max(float(u), 0.0), self.p_max)
        self.pressures = [u] + self.pressures[:-1]
        theta = sum(a * t for a, t in zip(self.arx.a, self.thetas)) + \
            sum(b * p for b, p in zip(self.arx.b, self.pressures)) + self.arx.c
        self.thetas = [theta] + self.thetas[:-1]
        return SimpleNamespace(observation=SimpleNamespace(tip_angle=theta))


def model_references(dt: float, seed: int, steps: int = 400):
    from finger_sim.reference import random_training

    return [random_training(100 * seed + i, duration=steps * dt) for i in range(MODEL_REFERENCES)]


def model_cost(controller, plant: ArxPlant, references) -> float:
    """[deg] mean over the references of the tracking error plus the objective's chatter charge."""
    errors, chatter = closed_loop(controller, references, None, plant, 400)
    return float(np.mean([e + CHATTER_DEG_PER_KPA * c for e, c in zip(errors, chatter)]))


def tune(models, settings, evaluations: int, seed: int, p_max: float) -> dict:
    """CMA-ES from the PI on the models only (an ArxModel, or several: the worst cost counts); the
    best FMC and its model cost against the PI's."""
    from .direct import cma_search, fmc_of, shipped_pi_gains, start_point

    models = [models] if isinstance(models, ArxModel) else list(models)
    dt = models[0].dt
    x0, scale = start_point(*shipped_pi_gains(), settings, dt)
    plants, references = [ArxPlant(m, p_max) for m in models], model_references(dt, seed)

    def cost(x) -> float:
        controller = fmc_of(x, scale, settings, p_max)
        return max(model_cost(controller, plant, references) for plant in plants)

    start = cost(x0)
    best_x, best, done = cma_search(x0, start, lambda xs: [cost(x) for x in xs], evaluations, seed)
    return dict(controller=fmc_of(best_x, scale, settings, p_max), model_cost_deg=best, start_model_cost_deg=start,
                evaluations=done)


def on_test(controller, config) -> tuple[float, float]:
    """(mean |e| [deg], RMS pressure step [kPa]) on `test` on the plant, 400 steps from rest, no
    ramp-in (as Table 5.1 and benchmarks/pi_on_test.py)."""
    from finger_sim.reference import trajectory_from_spec

    errors, chatter = closed_loop(controller, [trajectory_from_spec("test")], config, None, 400, ramp_in=0.0)
    return errors[0], chatter[0]


def model_based_fmc(arx: ArxSettings, settings=None, config=None) -> dict:
    """Collect, fit, tune: the FMC and what each stage gave (no file written)."""
    from .rl import Settings

    settings = settings or Settings(kind="fmc", algorithm="ddpg", plant=arx.plant)
    config = config or settings.config()
    t0 = time.perf_counter()
    theta, u = collect(settings, arx.samples, arx.seed, config)
    collected = time.perf_counter() - t0
    models, fits = [], []
    for na, nb in ROBUST_ORDERS if arx.robust else ((arx.na, arx.nb),):
        model, figures = fit(theta, u, na, nb, config.solver.dt)
        if not max(figures["poles"]) < 1.0:
            raise ValueError(f"the ARX model fitted to {arx.samples} samples (na {na}, nb {nb}) is unstable "
                             f"(largest pole {max(figures['poles']):.4f}); try other orders or more samples")
        models.append(model)
        fits.append(dict(figures, na=na, nb=nb))
    tuned = tune(models, settings, arx.evaluations, arx.seed, config.limits.p_max)
    return dict(tuned, model=models[0], models=models, fit=fits[0], fits=fits, samples=arx.samples, seed=arx.seed,
                dt=config.solver.dt, collect_s=round(collected, 2), wall_time_s=round(time.perf_counter() - t0, 2))


def write_arx(result: dict, folder, name: str = "fmc_arx") -> dict:
    """<name>.yaml (fmc_weights/1 with its provenance: the model and its fit) and arx.json."""
    import json
    from pathlib import Path

    import cma

    from fmc_controller import save_weights

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    m = result["model"]
    several = len(result["models"]) > 1
    provenance = dict(algorithm=f"CMA-ES (cma {cma.__version__}) on {'the worst of ' if several else ''}"
                                f"{len(result['models']) if several else 'an'} ARX model{'s' if several else ''} "
                                f"fitted to the first {result['samples']} samples of an FMC-DDPG training (PI actor, "
                                f"its exploration noise)",
                      training_samples=result["samples"], arx_a=list(m.a), arx_b=list(m.b), arx_c=m.c,
                      fit=result["fits"] if several else result["fit"], model_cost_deg=result["model_cost_deg"],
                      start_model_cost_deg=result["start_model_cost_deg"], evaluations=result["evaluations"],
                      seed=result["seed"], wall_time_s=result["wall_time_s"], date=datetime.date.today().isoformat())
    weights = save_weights(folder / f"{name}.yaml", result["controller"], result["dt"], provenance)
    summary = folder / "arx.json"
    summary.write_text(json.dumps(dict(provenance, weights=list(result["controller"].weights)), indent=2) + "\n")
    return dict(weights=weights, summary=summary)
