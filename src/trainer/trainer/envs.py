"""The tracking task as a gymnasium environment, on the simulator core in process.

One episode: 400 control steps (the paper's), from the finger at rest, tracking a reference
drawn from the training family (``finger_sim.reference.random_training``, never the test
trajectory), seeded by the environment's generator, and blended in from the rest angle over
the first ``ramp_in`` seconds: a reference starting 80 deg away from the resting finger would
fill the replay buffer with saturated transients that say nothing about tracking.

- Reward: r_t = -1000 (theta_t - theta^r_t)^2, theta in radians (so r is in 1/rad^2 units of
  the paper's formula: an error of 0.01 rad = 0.57 deg costs 0.1 per step); always in
  ``info["paper_reward"]``. ``reward_floor`` (e.g. -10, |e| > 5.7 deg) clips what the agent
  learns from, so that the critic's regression is not dominated by the large errors of
  transients it cannot avoid. ``reward="absolute"``: the agent learns from -1000 |e| (1 deg in
  rad) instead, equal to the paper's at |e| = 1 deg and linear in |e| like the paper's *measure*
  of tracking (Table 5.1's average |e|), which the squared reward weighs towards large errors.
- Action: the pressure increment. ``continuous``: a in [-1, 1], du = a * action_bound [Pa];
  ``discrete``: an index into ``increments`` (the paper's F = [f_0 ... f_m], Pa).
  u_t = clip(u_{t-1} + du, 0, p_max).
- Observation ``errors`` (for the FMC): [e_t, e_{t-1}, ..., e_{t-k}] / error_unit (default 1 deg,
  so that the values are O(1) for the networks), e = theta - theta^r, the current error first:
  exactly the FMC's memory; the exported weights are divided by error_unit back to Pa/rad.
- Observation ``context`` (an FMC whose critic sees more, trainer.fmc_policies): the errors as
  above, then theta_t, theta^r_t, theta^r_{t+1} [rad] and u_{t-1} / p_max (CONTEXT entries); the
  actor still reads only the errors.
- ``reward_scale``, ``reward_shift``: what the agent learns from is scale * r + shift, after the
  floor (a normalisation into [0, 1 - gamma] for FMC-DQN's sigmoid scores; rl.Settings).
- Observation ``tip`` (the paper's plain RL controllers, which observe "the position of the tip"; Sec. 5 of the paper specifies that position by the
  tip angle): [theta_t, theta^r_t, u_{t-1} / p_max] (rad, rad, 1): a policy cannot track a
  reference it is not shown, nor act incrementally without knowing its pressure. A controller
  node has exactly these three (state, reference, its own last command).
- ``reset(options={"reference": trajectory})`` runs a given reference instead of a drawn one
  (validation).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from finger_sim import FingerConfig, FingerSim, StepFailedError
from finger_sim.reference import random_training

REWARDS = ("squared", "absolute")
OBSERVATIONS = ("errors", "context", "tip")
CONTEXT = 4
"""Entries a ``context`` observation adds to the errors: theta_t, theta^r_t, theta^r_{t+1} [rad], u_{t-1} / p_max."""
ONE_DEGREE = math.radians(1.0)
FAILURE_REWARD = -1000.0 * math.pi ** 2
"""Reward of a step the simulator refused (the episode ends): the worst possible tracking."""


RAMP_IN = 1.0
"""[s] how long a reference is blended in from the resting finger's angle, in training and in
validation alike (every run starts from rest, and the test trajectory starts there)."""


def blend_in(reference, start: float, ramp_in: float = RAMP_IN):
    """theta^r(t), blended in from ``start`` (the rest angle) over the first ``ramp_in`` seconds by a
    smoothstep: a reference that starts 80 deg away from the resting finger would otherwise fill
    the replay buffer (and a validation score) with saturated transients that say nothing about tracking."""
    def target(t: float) -> float:
        r = float(reference(t))
        if t >= ramp_in:
            return r
        s = t / ramp_in
        s = s * s * (3.0 - 2.0 * s)
        return start + s * (r - start)

    return target


@dataclass(frozen=True)
class Sample:
    """What a backend reports after a step: the tip angle [rad] and tip position [m]."""

    tip_angle: float
    tip_position: tuple[float, float]


class InProcessBackend:
    """The fast path: the simulator core called directly.

    A backend offers ``dt``, ``p_max``, ``reset() -> Sample`` (the finger at rest),
    ``send(pressure)`` and ``receive() -> Sample`` (one control step; split so that a vectorised
    environment can send to every simulator before waiting for any), and ``close()``. A step the
    simulator refuses raises ``finger_sim.StepFailedError``.
    """

    def __init__(self, sim: FingerSim | None = None, config: FingerConfig | None = None):
        self.sim = sim or FingerSim(config or FingerConfig())
        cfg = self.sim.model.config
        self.dt, self.p_max = cfg.solver.dt, cfg.limits.p_max
        self._pressure: float | None = None
        self.step_seconds = 0.0
        """Wall time spent in the simulator's steps (where a training's time goes)."""

    def _sample(self, o) -> Sample:
        return Sample(float(o.tip_angle), (float(o.tip_position[0]), float(o.tip_position[1])))

    def reset(self) -> Sample:
        self.sim.reset()
        self._pressure = None
        return self._sample(self.sim.observe())

    def send(self, pressure: float) -> None:
        self._pressure = float(pressure)

    def receive(self) -> Sample:
        pressure, self._pressure = self._pressure, None
        t0 = time.perf_counter()
        try:
            return self._sample(self.sim.step(pressure).observation)
        finally:
            self.step_seconds += time.perf_counter() - t0

    def close(self) -> None:
        pass


class FingerTrackingEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, observation: str = "errors", memory_units: int = 4, action: str = "continuous",
                 action_bound: float = 2000.0, increments=(-2000.0, -500.0, -100.0, 0.0, 100.0, 500.0, 2000.0),
                 episode_steps: int = 400, error_unit: float = math.radians(1.0), ramp_in: float = RAMP_IN,
                 reward_floor: float | None = None, reward: str = "squared",
                 reward_scale: float = 1.0, reward_shift: float = 0.0,
                 config: FingerConfig | None = None, sim: FingerSim | None = None, backend=None):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATIONS)}, got {observation!r}")
        if not (math.isfinite(reward_scale) and reward_scale > 0 and math.isfinite(reward_shift)):
            raise ValueError(f"reward_scale must be > 0 and reward_shift finite, got {reward_scale!r}, {reward_shift!r}")
        self.reward_scale, self.reward_shift = float(reward_scale), float(reward_shift)
        if action not in ("continuous", "discrete"):
            raise ValueError(f"action must be 'continuous' or 'discrete', got {action!r}")
        if memory_units < 0 or episode_steps < 1 or not action_bound > 0 or not error_unit > 0:
            raise ValueError("memory_units >= 0, episode_steps >= 1, action_bound > 0 and error_unit > 0 are required")
        self.error_unit = float(error_unit)
        if not ramp_in >= 0:
            raise ValueError(f"ramp_in must be >= 0 s, got {ramp_in!r}")
        self.ramp_in = float(ramp_in)
        if reward_floor is not None and not reward_floor < 0:
            raise ValueError(f"reward_floor must be < 0 (or None), got {reward_floor!r}")
        self.reward_floor = reward_floor
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")
        self.reward_kind = reward
        self.backend = backend or InProcessBackend(sim, config)
        self.dt, self.p_max = self.backend.dt, self.backend.p_max
        self.obs_kind, self.k, self.act_kind = observation, memory_units, action
        self.action_bound = float(action_bound)
        self.increments = np.asarray(increments, float)
        self.episode_steps = episode_steps
        if action == "continuous":
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        else:
            self.action_space = gym.spaces.Discrete(len(self.increments))
        if observation == "errors":  # in units of error_unit; an angle error never exceeds half a turn
            bound = math.pi / self.error_unit
            self.observation_space = gym.spaces.Box(-bound, bound, shape=(memory_units + 1,), dtype=np.float32)
        elif observation == "context":
            bound = math.pi / self.error_unit
            low = np.array([-bound] * (memory_units + 1) + [-math.pi] * 3 + [0.0], np.float32)
            high = np.array([bound] * (memory_units + 1) + [math.pi] * 3 + [1.0], np.float32)
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        else:  # tip angle [rad], reference [rad], pressure / p_max
            self.observation_space = gym.spaces.Box(np.array([-math.pi, -math.pi, 0], np.float32),
                                                    np.array([math.pi, math.pi, 1], np.float32), dtype=np.float32)
        self.reference = None
        self._last: Sample | None = None

    # ---- gymnasium ---------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._last = self.backend.reset()
        if options and options.get("reference") is not None:  # a given reference (validation)
            self.reference = options["reference"]
        else:
            self.reference = random_training(int(self.np_random.integers(2**31 - 1)),
                                             duration=self.episode_steps * self.dt)
        self.t, self.u = 0, 0.0
        self._rest_angle = self._last.tip_angle
        self._target = blend_in(self.reference, self._rest_angle, self.ramp_in) if self.ramp_in > 0 else self.reference
        self.errors = np.zeros(self.k + 1)
        self.errors[0] = self._rest_angle - self.target(0)
        return self._observation(), {"reference": self.reference.describe()["spec"]}

    def step(self, action):
        self.send_action(action)
        return self.finish_step(self.backend.receive)

    # ---- the two halves of a step (a vectorised environment sends to every backend first) ----
    def send_action(self, action) -> float:
        """The pressure for this step (u_{t-1} + increment, clipped), sent to the backend."""
        self.u = min(max(self.u + self._increment(action), 0.0), self.p_max)
        self.backend.send(self.u)
        return self.u

    def finish_step(self, receive):
        """Receive the backend's sample (``receive()``) and make gymnasium's five-tuple."""
        info = {"pressure": self.u}
        try:
            self._last = receive()
        except StepFailedError as exc:  # the finger cannot go there: end the episode, say why
            info["failure"] = str(exc)
            info["paper_reward"] = FAILURE_REWARD
            floor = FAILURE_REWARD if self.reward_floor is None else self.reward_floor
            return self._observation(), floor, True, False, info
        self.t += 1
        e = self._last.tip_angle - self.target(self.t)
        self.errors = np.roll(self.errors, 1)
        self.errors[0] = e
        reward = -1000.0 * e * e
        info["paper_reward"] = reward
        if self.reward_kind == "absolute":
            reward = -1000.0 * ONE_DEGREE * abs(e)
        if self.reward_floor is not None:
            reward = max(reward, self.reward_floor)
        reward = self.reward_scale * reward + self.reward_shift
        truncated = self.t >= self.episode_steps
        return self._observation(), float(reward), False, truncated, info

    def close(self):
        self.backend.close()

    # ---- pieces ------------------------------------------------------------------------
    def target(self, k: int) -> float:
        """theta^r at step k: the drawn reference, blended in from the rest angle over ``ramp_in``
        seconds (smoothstep), as every run starts from rest and the test trajectory starts there."""
        return self._target(k * self.dt)

    def _increment(self, action) -> float:
        if self.act_kind == "discrete":
            return float(self.increments[int(action)])
        a = float(np.clip(np.asarray(action, float).reshape(-1)[0], -1.0, 1.0))
        return a * self.action_bound

    def _observation(self) -> np.ndarray:
        if self.obs_kind in ("errors", "context"):
            errors = np.clip(self.errors, -math.pi, math.pi) / self.error_unit
            if self.obs_kind == "errors":
                return errors.astype(np.float32)
            context = [self._last.tip_angle, self.target(self.t), self.target(self.t + 1), self.u / self.p_max]
            return np.concatenate([errors, np.clip(context, [-math.pi] * 3 + [0.0], [math.pi] * 3 + [1.0])]).astype(np.float32)
        return np.array([self._last.tip_angle, self.target(self.t), self.u / self.p_max], dtype=np.float32)
