"""The finger's RL controllers with Stable-Baselines3: configured, not rewritten.

Two kinds, three algorithms each (``train(Settings(kind, algorithm, ...))``):

- ``fmc``: the paper's finite memory controllers (Algorithms 1-3). The observation is the error
  memory [e_t ... e_{t-k}] and the actor is a single layer without a bias (fmc_policies): DDPG
  ``net_arch pi=[]`` is tanh(w . e) (the paper's tanh); SAC ``pi=[]`` has a linear mean (the
  paper's linear) that SB3 squashes by tanh into the action bound, so its deterministic action is
  tanh(w . e) too; DQN's Q-network is one layer of sigmoid scores over the increments,
  sigmoid(W e + b) (the paper's sigmoid; ``dqn_hidden_units`` > 0 gives the earlier variant
  with a hidden layer, its own row). The set-up a practitioner would use is in Settings, each
  choice a named field: the actor starts as the tuned PI, learning starts after one batch, several
  updates per sample, separate actor and critic rates, small exploration, a normalised reward, a
  critic that also sees theta, the reference preview and the pressure. Exported as
  ``fmc_weights/1`` files the ``fmc_controller`` node loads.
- ``rl``: the paper's plain RL controllers for comparison: three-layer networks (two hidden
  layers of 64) with ReLU (DDPG), sigmoid (DQN) and ReLU (SAC), observing the tip angle, the
  reference and the pressure (envs.py). Exported as an ``rl_policy/1`` folder (policy.py) the
  ``rl_controller`` node loads.

Selection. The paper keeps the weights of the best mean episode reward (``selection="episode"``).
Training episodes draw different references, some far harder than others, so that rule mostly
picks the episode with the easiest reference; the default ``selection="validation"`` instead
runs the noise-free policy every ``validate_every`` episodes (and, for FMC-DDPG, after each of
the first episodes its actor learns: ``validate_after_delay``) on fixed references of the training
family (never the test trajectory) and keeps the lowest score of ``objective.py`` (the error in
excess of the feasibility oracle's), the objective the PI and the direct FMC are tuned by too.
At 400, 800, 2 000, 4 000, 8 000 and 20 000 samples the best so far is copied to
``checkpoints/`` (the paper's sample-efficiency claim). The best so far is written to disk at once,
so an interrupted training (Ctrl-C, SIGTERM) leaves usable best weights.
"""
from __future__ import annotations

import csv
import datetime
import json
import math
import os
import platform
import shutil
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from finger_common.settings import check_ranges
from finger_sim import FingerConfig
from finger_sim.config import PLANTS, plant_config
from .envs import CONTEXT, ONE_DEGREE, FingerTrackingEnv
from .objective import VALIDATION_SEEDS, ValidationObjective, geometric_mean

KINDS = ("fmc", "rl")
ACTOR_INITS = ("pi", "zero", "random")
CRITIC_INPUTS = ("context", "errors")
REFERENCE_PI = {"physical": (2000.0, 640000.0), "linear": (2e4, 3.2e6)}
"""(kp [Pa/rad], ki [Pa/(rad s)]) the FMC actors start from on each plant: the physical finger's is the
shipped pi_controller.yaml (`trainer pi --workers 2`, 2026-12-24, the objective with ramp-in and the
chatter charge; kp 4 000 by the earlier objective before; a test keeps the two equal), the linear toy's
the grid's choice on the training family in the committed linear-toy report (docs/reproduction.md)."""
CHECKPOINT_SAMPLES = (400, 800, 2000, 4000, 8000, 20000)
"""Sample counts at which the best controller so far is kept (the paper's 400-sample claim)."""
ALGORITHMS = ("ddpg", "dqn", "sac")
SELECTIONS = ("validation", "episode")


@dataclass(frozen=True)
class Settings:
    """One training. Hyperparameters not set here take the per-algorithm defaults of DEFAULTS."""

    kind: str = field(default="fmc", metadata=dict(choices=KINDS))
    """fmc: a finite memory controller; rl: one of the paper's plain RL controllers."""
    algorithm: str = field(default="ddpg", metadata=dict(choices=ALGORITHMS))
    """the SB3 algorithm."""
    episodes: int = field(default=60, metadata=dict(range=(1, 10**6), unit="episodes of 400 steps"))
    """training episodes."""
    seed: int = field(default=0, metadata=dict(range=(0, 2**32 - 1)))
    """the seed of the agent, the references and the noise."""
    memory_units: int = field(default=4, metadata=dict(range=(0, 100)))
    """k, the FMC's past errors (k + 1 taps with the current one)."""
    action_bound: float = field(default=8000.0, metadata=dict(range=(1.0, 1e7), unit="Pa"))
    """[Pa] the pressure increment of a unit action (continuous actions), 0.8 p_max. Measured on
    the earlier 25 kPa plant: below ~0.8 p_max the tanh caps the increments the tuned PI uses at
    fast steps (the PI written as a tanh FMC lost 11 % of its accuracy at 0.2 p_max, 3 % at 0.4,
    0.5 % at 0.8)."""
    increments: tuple[float, ...] = field(default=(-2560.0, -1280.0, -640.0, -320.0, -160.0, -80.0, -40.0, -20.0, 0.0,
                                                   20.0, 40.0, 80.0, 160.0, 320.0, 640.0, 1280.0, 2560.0),
                                          metadata=dict(range=(-1e7, 1e7), unit="Pa"))
    """[Pa] the paper's F for DQN: a factor 2 apart, from 20 Pa (a third of the tuned PI's RMS step on
    the physical finger) to 0.26 p_max, finer than the earlier 11 a factor 3 apart (40 to 3 200 Pa).
    Measured (in process, 2026-12-24; docs/training.md): the PI rounded to them (FMC-DQN's start)
    scores 0.599 deg on validation against 0.686 with the earlier 11, and 0.111 deg at a 0.080 kPa
    RMS step on `test` against 0.136 at 0.108. On the earlier 25 kPa plant a factor 3 beat a factor
    4 (FMC-DQN on test: 0.20 / 0.24 against 0.54 / 0.51 deg after 16 000 / 20 000 samples)."""
    reward_floor: float | None = field(default=-1.0, metadata=dict(range=(-1e9, 0.0)))
    """The agent's per-step reward is clipped here (|e| > 1.8 deg); curves keep the paper's reward.
    Measured on FMC-DDPG on the earlier 25 kPa linear plant (test trajectory, in process): no clip
    1.3-1.4 deg and erratic, -10: 1.0-1.4, -3: 1.18, -1: 0.82-0.84, -0.3: 0.83; that plant's tuned
    PI 0.70 (docs/training.md)."""
    reward: str = field(default="squared", metadata=dict(choices=("squared", "absolute")))
    """What the agent learns from: the paper's squared error, or "absolute" (envs.py). Measured worse
    for FMC-DDPG on the earlier linear plant: 1.33-1.37 deg on the test trajectory."""
    selection: str = field(default="validation", metadata=dict(choices=SELECTIONS))
    """keep the best validation error (objective.py), or the paper's best mean episode reward."""
    validation_seeds: tuple[int, ...] = field(default=VALIDATION_SEEDS, metadata=dict(range=(0, 2**32 - 1)))
    """the training-family references the validation runs (never the test trajectory)."""
    validate_every: int = field(default=4, metadata=dict(range=(1, 10**6), unit="episodes"))
    """Episodes between validations (also after the first and the last, and at every checkpoint):
    validation runs 6 references of 400 steps, six times an episode's simulation."""
    validate_after_delay: int | None = field(default=None, metadata=dict(range=(0, 10**6), unit="episodes"))
    """FMC actors (DDPG, SAC): the first this many episodes after ``actor_delay`` are each validated,
    since an actor that starts from the PI moves fastest, and may pass its best, when it starts
    learning; None: the algorithm's own, VALIDATE_AFTER_DELAY (DDPG 4, SAC 0). Measured for DDPG on
    the physical finger (seeds 0-4, 2026-12-25, docs/training.md): validated every episode it keeps
    episodes 6, 6, 6, 22 and 7, each better than the PI on the selection score; validated every 4
    episodes it kept its start on seeds 1 and 2."""
    hyperparameters: dict = field(default_factory=dict)
    """Overrides of the SB3 constructor arguments in DEFAULTS (e.g. learning_rate, gamma)."""
    actor_init: str = field(default="pi", metadata=dict(choices=ACTOR_INITS))
    """FMC actors: the taps they start from (FMC-DQN: its single layer's scores, whose greedy increment
    is those taps' rounded to the nearest increment: fmc_policies.set_scores_from_taps). 'pi': the plant's tuned PI (REFERENCE_PI, or
    --initial-pi) written in the actor's units, so training starts from a stable loop; 'zero': no
    taps; 'random': PyTorch's uniform draw (the paper's "randomly initialize": taps of random signs,
    several times the PI's). Measured here: about +-0.45 per degree, 3 times the linear toy's PI gain
    (docs/training.md)."""
    initial_pi: str = ""
    """A PI params or weights file (pi_controller.yaml or pi.yaml from `trainer pi`) for actor_init 'pi',
    instead of REFERENCE_PI; its dt and p_max must be the plant's."""
    learning_starts: int = field(default=256, metadata=dict(range=(1, 10**7), unit="samples"))
    """Samples before the first update: one batch (what acts before it: ``warmup``)."""
    warmup: str = field(default="actor", metadata=dict(choices=("actor", "uniform")))
    """FMC actors: what acts before learning starts. 'actor': the initial actor plus the exploration
    noise; 'uniform': SB3's uniform random actions (bang-bang increments of +-action_bound)."""
    gradient_steps: int = field(default=4, metadata=dict(range=(1, 100)))
    """Updates per sample (every algorithm's train_freq is 1 step)."""
    actor_learning_rate: float | None = field(default=None, metadata=dict(range=(1e-8, 1.0)))
    """Adam's rate for the FMC actor (DDPG, SAC); None: the algorithm's own on the plant,
    ACTOR_LEARNING_RATE (DDPG 2e-6 on the physical finger and 1e-5 on the toy, SAC 1e-4). Each step
    moves the taps by about this much (per degree, in units of action_bound), and there are
    gradient_steps of them a sample, so it must be small against the PI's taps (-0.074 and 0.0044
    in these units on the physical finger). Measured there (seed 0, 2026-12-24): FMC-DDPG at 1e-4
    went from the PI's 0.46 deg on validation to 40 deg within three episodes of the actor's first
    update (docs/training.md). Measured there too (seed 0, 2026-12-25,
    benchmarks/ddpg_critic_gradient.py): at 1e-5 the actor beats the PI on its own objective for
    the first 400 samples it learns and then overshoots; at 2e-6 it is 15 % better after 400 and
    falls back below the PI by 2 000 samples of learning."""
    actor_delay: int = field(default=2000, metadata=dict(range=(0, 10**7), unit="samples"))
    """FMC actors (DDPG, SAC): samples before the actor learns at all (the critic learns from the first
    batch): until the critic knows the initial actor's values its gradient undoes the PI the actor
    starts as (benchmarks/ablate_fmc.py)."""
    critic_learning_rate: float = field(default=1e-3, metadata=dict(range=(1e-8, 1.0)))
    """Adam's rate for the critics (and DQN's Q-network, FMC kind)."""
    exploration_sigma: float = field(default=0.05, metadata=dict(range=(0.0, 1.0), unit="of action_bound"))
    """DDPG's Gaussian action noise (0.05 * 8 kPa = 400 Pa a step): it adds to an increment, so it
    accumulates into a random walk of the pressure, but the critic's slope in the action is all
    DDPG's actor learns from. Measured on the physical finger with 0.015: that slope was too poorly
    known, and the actor's updates took it from the PI's 0.46 deg on validation to 5 deg
    (docs/training.md)."""
    reward_normalisation: bool = True
    """The agent learns from (1 - gamma) (r - floor) / -floor, in [0, 1 - gamma] per step, so that
    returns lie in [0, 1] (needed by FMC-DQN's sigmoid scores, and the critics' scale for every
    method); needs reward_floor."""
    critic_inputs: str = field(default="context", metadata=dict(choices=CRITIC_INPUTS))
    """FMC kind: what the critic sees besides the action. 'context': the errors and theta, the
    reference and the next one, and the pressure (fmc_policies); 'errors': the errors only, as the actor."""
    dqn_epsilon_start: float = field(default=1.0, metadata=dict(range=(0.0, 1.0)))
    """FMC-DQN: where its epsilon-greedy exploration starts (SB3's 1.0: uniform random increments at
    first), falling to exploration_final_eps over exploration_fraction of the training."""
    dqn_hidden_units: int = field(default=0, metadata=dict(range=(0, 4096)))
    """FMC-DQN: 0, the paper's single layer of sigmoid scores; > 0, a hidden layer of that many sigmoid
    units before linear scores (the earlier variant, reported as its own row)."""
    mesh_nodes: int = field(default=0, metadata=dict(range=(0, 200_000)))
    """0: the plant's own mesh."""
    plant: str = field(default="physical", metadata=dict(choices=PLANTS))
    """'physical' (the default finger) or 'linear' (finger_sim.linear_finger(): faster, not the
    finger's physics; for quick experiments and tests). How much faster: docs/simulator.md,
    with the command that says so."""

    def __post_init__(self):
        check_ranges(self)
        self.config()  # the plant's own checks (ConfigError, a ValueError: e.g. mesh_nodes in [50, 200000])
        if self.hyperparameters:
            self._check_hyperparameters()
        if self.kind == "fmc" and self.algorithm == "dqn" and self.dqn_hidden_units and self.actor_init != "random":
            raise ValueError(f"actor_init {self.actor_init!r} needs FMC-DQN's single layer (the PI's scores); with "
                             f"dqn_hidden_units {self.dqn_hidden_units} choose actor_init 'random'")
        if self.reward_normalisation and self.reward_floor is None:
            raise ValueError("reward_normalisation needs a reward_floor (it maps [floor, 0] onto [0, 1 - gamma])")
        if self.kind == "fmc" and self.actor_init == "pi":
            self.initial_gains()  # a PI file for another plant is one line now, not after the simulator is built

    def initial_gains(self) -> tuple[float, float]:
        """(kp, ki) of the PI the FMC actor starts from (ValueError naming the file for a wrong one).
        A file is read once: the actor's taps and the provenance then name the same gains."""
        if not self.initial_pi:
            return REFERENCE_PI[self.plant]
        read = self.__dict__.get("_initial_gains")
        if read is None or read[0] != self.initial_pi:
            from .pi_tuning import read_pi_gains

            cfg = self.config()
            read = (self.initial_pi, read_pi_gains(self.initial_pi, cfg.solver.dt, cfg.limits.p_max, self.plant))
            object.__setattr__(self, "_initial_gains", read)
        return read[1]

    @property
    def gamma(self) -> float:
        hp = dict(DEFAULTS[(self.kind, self.algorithm)])
        hp.update(self.hyperparameters)
        return float(hp.get("gamma", 0.99))

    def _check_hyperparameters(self):
        """Only what the SB3 constructor takes (and this project's ``noise``): a typo is one line, not
        a TypeError from inside SB3 after the environment was built."""
        import inspect

        import stable_baselines3

        cls = getattr(stable_baselines3, self.algorithm.upper())
        known = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env"} | {"noise"}
        unknown = sorted(set(self.hyperparameters) - known)
        if unknown:
            raise ValueError(f"--set {unknown[0]}: not an argument of SB3's {cls.__name__} (it takes "
                             f"{', '.join(sorted(known))})")

    @property
    def label(self) -> str:
        return f"FMC-{self.algorithm.upper()}" if self.kind == "fmc" else self.algorithm.upper()

    def config(self) -> FingerConfig:
        return plant_config(self.plant, **({"mesh_nodes": self.mesh_nodes} if self.mesh_nodes else {}))


# SB3 constructor arguments per (kind, algorithm); the FMC kind's rates, warm-up, updates and noise
# come from Settings (sb3_arguments), the plain RL controllers' are the measured choices below
DEFAULTS = {
    ("fmc", "ddpg"): dict(gamma=0.9, batch_size=256, policy_kwargs=dict(net_arch=dict(pi=[], qf=[64, 64]))),
    ("fmc", "sac"): dict(gamma=0.9, batch_size=256, target_entropy=-3.0,
                         policy_kwargs=dict(net_arch=dict(pi=[], qf=[64, 64]), log_std_init=-3.0)),
    ("fmc", "dqn"): dict(gamma=0.9, batch_size=256, exploration_fraction=0.3, exploration_final_eps=0.02,
                         target_update_interval=400, policy_kwargs=dict(net_arch=[])),
    ("rl", "ddpg"): dict(learning_rate=1e-3, gamma=0.9, batch_size=256, learning_starts=400, noise=0.05,
                         policy_kwargs=dict(net_arch=dict(pi=[64, 64], qf=[64, 64]), activation_fn="relu")),
    ("rl", "sac"): dict(learning_rate=1e-3, gamma=0.9, batch_size=256, learning_starts=400, target_entropy=-3.0,
                        policy_kwargs=dict(net_arch=dict(pi=[64, 64], qf=[64, 64]), activation_fn="relu",
                                           log_std_init=-3.0)),
    ("rl", "dqn"): dict(learning_rate=1e-3, gamma=0.9, batch_size=256, learning_starts=400,
                        exploration_fraction=0.3, exploration_final_eps=0.02, target_update_interval=400,
                        train_freq=1, policy_kwargs=dict(net_arch=[64, 64], activation_fn="sigmoid")),
}
"""The plain RL controllers' choices (docs/training.md): the actor sees errors in degrees, increments
of up to 0.8 p_max (``Settings.action_bound``), exploration small enough that the random walk it
adds to the pressure (the action is an increment) does not swamp tracking: Gaussian sigma 0.05 for
DDPG, SAC's initial std exp(-3) and target entropy -3 (its default, -1, keeps about 1.8 kPa of
noise), and a short horizon (gamma 0.9, about the finger's rise time of 10-15 steps)."""


ACTOR_LEARNING_RATE = {("ddpg", "physical"): 2e-6, ("ddpg", "linear"): 1e-5,
                       ("sac", "physical"): 1e-4, ("sac", "linear"): 1e-4}
"""The FMC actor's Adam rate where ``Settings.actor_learning_rate`` is None, by (algorithm, plant):
Adam moves each tap by about the rate an update, so the rate goes with the size of the PI's taps
it starts from (-0.074 and 0.0044 per degree on the physical finger, 5-10 times those on the toy).
SAC's stochastic actor improved on the PI at 1e-4 (validation excess 0.491 -> 0.454 deg in 60
episodes). Measured for DDPG (docs/training.md): on the physical finger at 1e-5 the actor
overshoots the optimum its critic points to and the selection keeps the start (the PI) on four
of five seeds; at 2e-6, validated every episode, it beats the PI on its own objective and on the
selection score on all five (seeds 0-4, 2026-12-25; validate_after_delay); on the linear toy 2e-6
keeps the start in 20 episodes and 1e-5 improves on the PI's `test` error (benchmarks/ablate_fmc.py)."""


VALIDATE_AFTER_DELAY = {"ddpg": 4, "sac": 0}
"""``Settings.validate_after_delay`` where it is None, by algorithm (FMC kind). DDPG's actor gains
on the PI in the 400-800 samples after its delay and then overshoots (docs/training.md); SAC's
stays near its best, and its validations run almost whole, so it keeps the every-4 schedule."""


def validates_after_delay(settings: Settings) -> int:
    """Episodes after actor_delay that are each validated (0 for a kind or algorithm without a delay)."""
    if settings.kind != "fmc" or settings.algorithm not in VALIDATE_AFTER_DELAY:
        return 0
    n = settings.validate_after_delay
    return VALIDATE_AFTER_DELAY[settings.algorithm] if n is None else n


def sb3_arguments(settings: Settings) -> dict:
    """The SB3 constructor arguments of a training (plus this project's ``noise`` and
    ``actor_learning_rate``): DEFAULTS, the FMC kind's named settings, then ``hyperparameters``."""
    hp = json.loads(json.dumps(DEFAULTS[(settings.kind, settings.algorithm)]))  # a deep copy
    if settings.kind == "fmc":
        hp.update(learning_rate=settings.critic_learning_rate, learning_starts=settings.learning_starts,
                  train_freq=1, gradient_steps=settings.gradient_steps)
        if settings.algorithm == "ddpg":
            hp["noise"] = settings.exploration_sigma
        if settings.algorithm in ("ddpg", "sac"):
            hp["actor_learning_rate"] = (ACTOR_LEARNING_RATE[settings.algorithm, settings.plant]
                                         if settings.actor_learning_rate is None
                                         else settings.actor_learning_rate)
        if settings.algorithm == "dqn":
            hp["exploration_initial_eps"] = settings.dqn_epsilon_start
        if settings.algorithm == "dqn" and settings.dqn_hidden_units:
            hp["policy_kwargs"] = dict(net_arch=[settings.dqn_hidden_units], activation_fn="sigmoid")
    hp.update(settings.hyperparameters)
    return hp


def env_arguments(settings: Settings) -> dict:
    """The environment a training's agent sees (make_env; the topic backend's vectorised one too)."""
    if settings.kind == "rl":
        observation = "tip"
    else:
        observation = "context" if settings.critic_inputs == "context" and settings.algorithm != "dqn" else "errors"
    scale, shift = 1.0, 0.0
    if settings.reward_normalisation:  # [floor, 0] -> [0, 1 - gamma]
        scale = (1.0 - settings.gamma) / -settings.reward_floor
        shift = 1.0 - settings.gamma
    return dict(observation=observation, memory_units=settings.memory_units,
                action="discrete" if settings.algorithm == "dqn" else "continuous", action_bound=settings.action_bound,
                increments=settings.increments, reward_floor=settings.reward_floor, reward=settings.reward,
                reward_scale=scale, reward_shift=shift)


def make_env(settings: Settings, backend=None, sim=None, episode_steps: int = 400) -> FingerTrackingEnv:
    return FingerTrackingEnv(**env_arguments(settings), episode_steps=episode_steps,
                             config=None if sim else settings.config(), sim=sim, backend=backend)


def pi_taps(kp: float, ki: float, settings: Settings) -> list[float]:
    """The incremental PI as the FMC actor's taps, in its units (errors per degree, the environment's
    error_unit; increments per action_bound; tanh(z) ~ z where the PI's increments are small against
    the bound); 0 on the older taps."""
    dt, unit = settings.config().solver.dt, ONE_DEGREE
    w = [-(kp + ki * dt), kp] + [0.0] * settings.memory_units
    return [wi * unit / settings.action_bound for wi in w[:settings.memory_units + 1]]


def initial_taps(settings: Settings) -> list[float]:
    """The taps an FMC starts from (actor_init 'pi' or 'zero'), in the actor's units."""
    if settings.actor_init == "pi":
        return pi_taps(*settings.initial_gains(), settings)
    return [0.0] * (settings.memory_units + 1)


def make_model(settings: Settings, env, tensorboard_log: str | None = None):
    """The SB3 algorithm configured for the paper's actor (fmc_policies for the FMC kind)."""
    import torch
    from stable_baselines3 import DDPG, DQN, SAC
    from stable_baselines3.common.noise import NormalActionNoise

    from . import fmc_policies

    hp = sb3_arguments(settings)
    policy_kwargs = dict(hp.pop("policy_kwargs"))
    if "activation_fn" in policy_kwargs:
        policy_kwargs["activation_fn"] = {"relu": torch.nn.ReLU, "sigmoid": torch.nn.Sigmoid,
                                          "tanh": torch.nn.Tanh}[policy_kwargs["activation_fn"]]
    noise = hp.pop("noise", None)
    if noise:
        hp["action_noise"] = NormalActionNoise(np.zeros(1), noise * np.ones(1))
    actor_rate = hp.pop("actor_learning_rate", None)
    policy, algorithm = "MlpPolicy", {"ddpg": DDPG, "dqn": DQN, "sac": SAC}[settings.algorithm]
    fmc = settings.kind == "fmc"
    context = env_arguments(settings)["observation"] == "context"  # env may be a VecEnv: ask the settings
    if fmc:
        expected = settings.memory_units + 1 + (CONTEXT if context else 0)
        if env.observation_space.shape != (expected,):
            raise ValueError(f"the environment's observations have shape {env.observation_space.shape}, these "
                             f"settings ({settings.memory_units} memory units, critic_inputs {settings.critic_inputs!r}) "
                             f"need ({expected},): build it with env_arguments(settings)")
    if fmc and settings.algorithm == "ddpg":
        algorithm = fmc_policies.FmcDDPG
        policy = fmc_policies.FmcTD3Policy if context else policy
    elif fmc and settings.algorithm == "sac":
        algorithm = fmc_policies.FmcSAC
        policy = fmc_policies.FmcSACPolicy if context else policy
    elif fmc and not settings.dqn_hidden_units and not policy_kwargs.get("net_arch"):
        algorithm, policy = fmc_policies.FmcDQN, fmc_policies.SigmoidScoresPolicy
    model = algorithm(policy, env, seed=settings.seed, policy_kwargs=policy_kwargs,
                      tensorboard_log=tensorboard_log, device="cpu", verbose=0, **hp)
    if settings.algorithm == "sac" and not hp.get("use_sde"):
        fmc_policies.set_initial_log_std(model, policy_kwargs.get("log_std_init", -3.0))
    if algorithm is fmc_policies.FmcDQN:
        model.warmup_with_actor = settings.warmup == "actor"
        if settings.actor_init != "random":
            fmc_policies.set_scores_from_taps(model, initial_taps(settings), settings.increments, settings.action_bound)
    if fmc and settings.algorithm != "dqn":
        model.actor_learning_rate, model.actor_delay = actor_rate, settings.actor_delay
        model.warmup_with_actor = settings.warmup == "actor"
        fmc_policies.freeze_actor_bias(model)
        if settings.actor_init != "random":
            fmc_policies.set_actor_taps(model, initial_taps(settings))
    return model


# ----------------------------------------------------------------------------- export

def fmc_of(model, env: FingerTrackingEnv, provenance: dict | None = None):
    """The FMC inside a trained SB3 model, in physical units (weights per rad)."""
    from fmc_controller import DiscreteFiniteMemoryController, FiniteMemoryController

    if env.act_kind == "discrete":  # Sequential(Linear, Sigmoid) (argmax: that of the Linear) or (Linear, Sigmoid, Linear)
        layers = [m for m in model.q_net.q_net if hasattr(m, "weight")]
        if len(layers) > 2:
            raise ValueError(f"an FMC-DQN has at most one (sigmoid) hidden layer, this Q-network has {len(layers) - 1}")

        def numbers(t, scale=1.0):
            return t.detach().cpu().numpy() / scale

        hidden_w = hidden_b = ()
        if len(layers) == 2:
            hidden_w = tuple(tuple(float(x) for x in row) for row in numbers(layers[0].weight, env.error_unit))
            hidden_b = tuple(float(x) for x in numbers(layers[0].bias))
            w = numbers(layers[1].weight)
        else:
            w = numbers(layers[0].weight, env.error_unit)
        b = numbers(layers[-1].bias)
        return DiscreteFiniteMemoryController(tuple(tuple(float(x) for x in row) for row in w),
                                              tuple(float(x) for x in b), tuple(float(f) for f in env.increments),
                                              env.p_max, provenance=provenance or {},
                                              hidden_weights=hidden_w, hidden_bias=hidden_b)
    from .fmc_policies import actor_layer

    layer = actor_layer(model)
    w = layer.weight.detach().cpu().numpy().ravel() / env.error_unit
    bias = float(layer.bias.detach().cpu().numpy()[0])
    if bias != 0.0:
        raise ValueError(f"the actor has a bias ({bias:g}): the paper's FMC has none (a constant ramp of the pressure)")
    return FiniteMemoryController(tuple(float(x) for x in w), 0.0, "tanh", env.action_bound, env.p_max,
                                  provenance=provenance or {})


def acting_parameters(model) -> bytes:
    """A digest of every parameter of what acts in validation: the actor (DDPG, SAC) or the
    Q-network (DQN), names and values bit for bit."""
    import hashlib

    net = model.actor if getattr(model, "actor", None) is not None else model.q_net
    digest = hashlib.sha256()
    for name, tensor in net.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().numpy().tobytes())
    return digest.digest()


def controller_of(model, env: FingerTrackingEnv, settings: Settings):
    """The deployable controller core of the model (what the node will run), for validation."""
    if settings.kind == "fmc":
        return fmc_of(model, env)
    from rl_controller.policy import PolicyController

    return PolicyController.from_model(model, env)


def export(model, env: FingerTrackingEnv, settings: Settings, path: Path, provenance: dict) -> Path:
    """The deployable file: fmc_weights/1 (.yaml) or an rl_policy/1 folder. Atomic."""
    if settings.kind == "fmc":
        from fmc_controller import save_weights

        return save_weights(path, fmc_of(model, env, provenance), env.dt, provenance)
    from rl_controller.policy import save_policy

    return save_policy(path, model, env, provenance)


# ----------------------------------------------------------------------------- the run

class Interrupted(Exception):
    pass


@dataclass
class TrainingRun:
    """One training in its folder ``<out>/<name>/``: the exported controller, curve.csv,
    summary.json and TensorBoard logs (tb/). Everything a report needs is in there. Made by
    `open_run`, which creates the folder and the environments."""

    settings: Settings
    name: str
    folder: Path
    env: object
    """The in-process environment: also the definition of observations and actions for the export."""
    train_env: object
    """What SB3 steps (e.g. a vectorised topic environment); `env` by default."""
    objective: ValidationObjective
    artifact: Path
    """The exported controller: <kind>_<algorithm>.yaml (an FMC) or a policy folder."""
    t0: float
    """perf_counter() when the run was opened: its wall times count from there."""
    progress: bool = True
    episode_rewards: list = field(default_factory=list)
    history: list = field(default_factory=list)
    best_score: float = math.inf
    best_at: dict = field(default_factory=dict)
    stop_requested: bool = False
    validation_seconds: float = 0.0
    checkpoints: dict = field(default_factory=dict)
    last_env_steps: int = 0
    """The environment steps at the previous episode's end (which checkpoints it passed)."""
    episodes_after_delay: int = 0
    """Episodes ended since the actor started learning (validates_after_delay)."""
    validated: dict = field(default_factory=dict)
    """Evaluations by acting_parameters: an actor validated before, bit for bit, is not run again."""

    # the callback's hook
    def episode_done(self, model, mean_reward: float, env_steps: int):
        t_val = time.perf_counter()
        self.episode_rewards.append(mean_reward)
        n = len(self.episode_rewards)
        checkpoints = [c for c in CHECKPOINT_SAMPLES if self.last_env_steps < c <= env_steps]
        self.last_env_steps = env_steps
        learning = env_steps > self.settings.actor_delay
        just_started = learning and self.episodes_after_delay < validates_after_delay(self.settings)
        self.episodes_after_delay += learning
        validate = (self.settings.selection == "episode" or checkpoints or n % self.settings.validate_every == 0
                    or n == 1 or n == self.settings.episodes or just_started)
        val = excess = chatter = math.nan
        stopped_after = None
        if validate:
            # the plant and the references are deterministic, so an actor validated before (an FMC
            # actor waiting out actor_delay is the initial one, bit for bit) has that score again,
            # without running the plant: no samples are spent on it, and none are counted
            # Under validation selection only whether an actor beats the best so far matters, so
            # its run stops once its score's lower bound passes the best (its figures then bounds,
            # `validation_stopped_after` in curve.csv); the curves plot the episodes' rewards.
            key = acting_parameters(model)
            e = self.validated.get(key)
            if e is None:
                beat = self.best_score if self.settings.selection == "validation" and math.isfinite(self.best_score) else None
                e = self.validated[key] = self.objective.evaluate(controller_of(model, self.env, self.settings), beat=beat)
            val, chatter, excess = geometric_mean(e.errors), geometric_mean(e.chatter), e.score
            stopped_after = e.stopped_after
        wall = time.perf_counter() - self.t0
        score = -mean_reward if self.settings.selection == "episode" else excess
        improved = validate and score < self.best_score
        if improved:
            self.best_score = score
            self.best_at = dict(episode=n, env_steps=env_steps, samples=env_steps + self.objective.samples,
                                wall_time_s=round(wall, 2), mean_episode_reward=mean_reward,
                                validation_error_deg=val, validation_excess_deg=excess, rms_step_kpa=chatter)
            export(model, self.env, self.settings, self.artifact, self.provenance(final=False))
        for c in checkpoints:  # what a training stopped after c samples would have returned
            self._checkpoint(c)
        self.history.append(dict(episode=n, env_steps=env_steps, validation_samples=self.objective.samples,
                                 samples=env_steps + self.objective.samples, wall_time_s=round(wall, 3),
                                 mean_episode_reward=mean_reward, validation_error_deg=val,
                                 validation_excess_deg=excess, rms_step_kpa=chatter,
                                 validation_stopped_after=stopped_after, best=improved))
        model.logger.record("finger/mean_episode_reward", mean_reward)
        if validate:
            model.logger.record("finger/validation_error_deg", val)
            model.logger.record("finger/validation_excess_deg", excess)
        model.logger.dump(env_steps)
        self._write_curve()
        self.validation_seconds += time.perf_counter() - t_val

    def validate_start(self, model) -> None:
        """The controller a PI-initialised FMC starts as is a candidate of the selection too (episode
        0): a training that never beats it returns it, and its provenance says so (episodes 0),
        instead of its least degraded episode. Its validation samples count like every other."""
        t_val = time.perf_counter()
        e = self.validated[acting_parameters(model)] = self.objective.evaluate(controller_of(model, self.env, self.settings))
        self.best_score = e.score
        self.best_at = dict(episode=0, env_steps=0, samples=self.objective.samples,
                            wall_time_s=round(time.perf_counter() - self.t0, 2), mean_episode_reward=None,
                            validation_error_deg=geometric_mean(e.errors), validation_excess_deg=e.score,
                            rms_step_kpa=geometric_mean(e.chatter))
        export(model, self.env, self.settings, self.artifact, self.provenance(final=False))
        self.validation_seconds += time.perf_counter() - t_val

    def _checkpoint(self, samples: int) -> None:
        """The best controller so far, copied to checkpoints/<samples><suffix> (sample-efficiency curves)."""
        if not self.best_at:
            return
        folder = self.folder / "checkpoints"
        folder.mkdir(exist_ok=True)
        target = folder / f"{samples}{self.artifact.suffix}"
        tmp = folder / f".{target.name}.tmp"
        if tmp.exists():
            shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()
        (shutil.copytree if self.artifact.is_dir() else shutil.copy2)(self.artifact, tmp)
        if target.is_dir():
            shutil.rmtree(target)
        tmp.replace(target)
        self.checkpoints[samples] = dict(path=str(target), best=dict(self.best_at))

    def provenance(self, final: bool, interrupted: bool = False) -> dict:
        s = self.settings
        hp = sb3_arguments(s)
        return dict(
            algorithm=f"{s.label} (stable-baselines3 {s.algorithm.upper()}, "
                      + ("single-layer actor" if s.kind == "fmc" else "three-layer networks") + ")",
            run=self.name, seed=s.seed, training_samples=self.best_at.get("env_steps", 0),
            samples_with_validation=self.best_at.get("samples", 0),
            episodes=self.best_at.get("episode", 0), episodes_run=len(self.episode_rewards),
            selection=s.selection, validation_seeds=list(s.validation_seeds), validate_every=s.validate_every,
            validate_after_delay=validates_after_delay(s),
            best=dict(self.best_at), date=datetime.date.today().isoformat(),
            complete=final and not interrupted, interrupted=interrupted,
            config=dict(memory_units=s.memory_units, action_bound=s.action_bound, increments=list(s.increments),
                        reward_floor=s.reward_floor, reward=s.reward, actor_init=s.actor_init,
                        initial_gains=list(s.initial_gains()) if s.actor_init == "pi" and s.kind == "fmc" else None,
                        critic_inputs=s.critic_inputs, reward_normalisation=s.reward_normalisation, warmup=s.warmup,
                        actor_delay=s.actor_delay,
                        mesh_nodes=s.mesh_nodes or s.config().mesh_nodes, plant=s.plant, sb3=json.loads(json.dumps(hp, default=str))),
        )

    def _write_curve(self):
        tmp = self.folder / ".curve.csv.tmp"
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.history[0]))
            w.writeheader()
            w.writerows(self.history)
        tmp.replace(self.folder / "curve.csv")

    def _install_stop_handlers(self) -> dict:
        """SIGINT/SIGTERM ask the training to stop after the current step; a second one stops at once.

        A cooperative stop, because an exception raised asynchronously inside a numba kernel (the
        simulator) surfaces as a SystemError from deep in SB3 rather than as a KeyboardInterrupt.
        """
        if threading.current_thread() is not threading.main_thread():
            return {}  # signals only reach the main thread; a caller in a thread handles its own

        def request_stop(signum, frame):
            if self.stop_requested:
                raise Interrupted(f"signal {signum}, again")
            self.stop_requested = True

        return {signum: signal.signal(signum, request_stop) for signum in (signal.SIGINT, signal.SIGTERM)}

    def train(self) -> dict:
        """Runs the whole budget (or until interrupted); returns the summary (also summary.json)."""
        import torch

        from .keep_best import KeepBest

        torch.set_num_threads(1)  # small networks: threads cost more than they give (measured)
        model = make_model(self.settings, self.train_env, tensorboard_log=str(self.folder / "tb"))
        s = self.settings
        if s.kind == "fmc" and s.actor_init == "pi" and s.selection == "validation":
            self.validate_start(model)
        interrupted = False
        previous = self._install_stop_handlers()
        try:
            model.learn(total_timesteps=self.settings.episodes * self.env.episode_steps,
                        callback=KeepBest(self), tb_log_name="sb3", progress_bar=self.progress)
        except (KeyboardInterrupt, Interrupted):
            interrupted = True
        except SystemError as e:  # an exception raised inside a numba kernel comes out wrapped
            if not isinstance(e.__cause__ or e.__context__, (KeyboardInterrupt, Interrupted)):
                raise
            interrupted = True
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        interrupted = interrupted or self.stop_requested
        wall = time.perf_counter() - self.t0
        sim_s = getattr(self.env.backend, "step_seconds", None) if self.train_env is self.env else None
        timing = dict(total_s=round(wall, 2), validation_and_export_s=round(self.validation_seconds, 2))
        if sim_s is not None:
            timing.update(simulation_s=round(sim_s, 2),
                          sb3_s=round(wall - sim_s - self.validation_seconds, 2),
                          note="sb3_s: the rest, i.e. SB3's gradient steps, action selection and buffer")
        summary = dict(timing=timing, label=self.settings.label, settings=asdict(self.settings), artifact=str(self.artifact),
                       wall_time_s=round(wall, 2), episodes_run=len(self.episode_rewards),
                       env_steps=int(model.num_timesteps), validation_samples=self.objective.samples,
                       samples=int(model.num_timesteps) + self.objective.samples, interrupted=interrupted,
                       best=self.best_at, checkpoints=self.checkpoints, objective=self.objective.describe(),
                       machine=f"{platform.machine()}, {os.cpu_count()} cores",
                       provenance=self.provenance(final=True, interrupted=interrupted))
        if self.best_at:  # the final provenance (complete, the whole run's figures) on the best file
            export_best_provenance(self.artifact, self.settings, summary["provenance"])
        (self.folder / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
        self.train_env.close()
        if self.train_env is not self.env:
            self.env.close()
        return summary


def open_run(settings: Settings, out: Path, name: str, train_env=None, progress: bool = True,
             floors: tuple | None = None) -> TrainingRun:
    """A training's folder ``<out>/<name>/`` made and its environments and validation objective
    built; ``floors``: the oracle's errors on the validation references, if the caller has them
    (else computed or cached under ``out``)."""
    t0 = time.perf_counter()
    folder = Path(out) / name
    folder.mkdir(parents=True, exist_ok=True)
    env = make_env(settings)
    objective = ValidationObjective(env.backend.sim.model.config, settings.validation_seeds, env.episode_steps,
                                    cache=Path(out), floors=floors)
    artifact = folder / f"{settings.kind}_{settings.algorithm}{'.yaml' if settings.kind == 'fmc' else ''}"
    return TrainingRun(settings, name, folder, env, train_env if train_env is not None else env, objective,
                       artifact, t0, progress)


def export_best_provenance(artifact: Path, settings: Settings, provenance: dict) -> None:
    """Rewrite the best file's provenance with the finished run's figures (weights untouched)."""
    if settings.kind == "fmc":
        import yaml

        from fmc_controller.weights import write_weights_data

        data = yaml.safe_load(artifact.read_text())
        data["provenance"] = json.loads(json.dumps(provenance, default=str))
        write_weights_data(artifact, data)  # signed anew over the new provenance
    else:
        from rl_controller.policy import rewrite_provenance

        rewrite_provenance(artifact, provenance)


def train(settings: Settings, out: Path = Path("runs"), name: str | None = None, env=None,
          progress: bool = True, floors=None) -> dict:
    """``env``: what SB3 steps (a gymnasium env or an SB3 VecEnv, e.g. over topics); default in process."""
    name = name or f"{settings.kind}_{settings.algorithm}_s{settings.seed}"
    return open_run(replace(settings), Path(out), name, train_env=env, progress=progress,
                    floors=None if floors is None else tuple(floors)).train()
