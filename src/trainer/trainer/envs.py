"""The tracking task as a gymnasium environment, on the simulator core in process.

One episode: 400 control steps (the paper's), from the finger at rest, tracking a reference
drawn from the training family (``finger_sim.reference.random_training``, never the test
trajectory), seeded by the environment's generator.

- Reward: r_t = -1000 (theta_t - theta^r_t)^2, theta in radians (so r is in 1/rad^2 units of
  the paper's formula: an error of 0.01 rad = 0.57 deg costs 0.1 per step).
- Action: the pressure increment. ``continuous``: a in [-1, 1], du = a * action_bound [Pa];
  ``discrete``: an index into ``increments`` (the paper's F = [f_0 ... f_m], Pa).
  u_t = clip(u_{t-1} + du, 0, p_max).
- Observation ``errors`` (for the FMC): [e_t, e_{t-1}, ..., e_{t-k}] in rad, e = theta - theta^r,
  the current error first: exactly the FMC's memory. ``tip`` (the paper's plain RL controllers,
  which "observe the position of the tip"): the tip position relative to rest [dm], the
  reference angle and the current pressure over p_max, since a policy cannot track a
  reference it is not shown nor act incrementally without knowing its pressure.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from finger_sim import FingerConfig, FingerSim, StepFailedError
from finger_sim.reference import random_training


class FingerTrackingEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, observation: str = "errors", memory_units: int = 4, action: str = "continuous",
                 action_bound: float = 2000.0, increments=(-2000.0, -500.0, -100.0, 0.0, 100.0, 500.0, 2000.0),
                 episode_steps: int = 400, config: FingerConfig | None = None, sim: FingerSim | None = None):
        if observation not in ("errors", "tip"):
            raise ValueError(f"observation must be 'errors' or 'tip', got {observation!r}")
        if action not in ("continuous", "discrete"):
            raise ValueError(f"action must be 'continuous' or 'discrete', got {action!r}")
        if memory_units < 0 or episode_steps < 1 or not action_bound > 0:
            raise ValueError("memory_units >= 0, episode_steps >= 1 and action_bound > 0 are required")
        self.sim = sim or FingerSim(config or FingerConfig())
        cfg = self.sim.model.config
        self.dt, self.p_max = cfg.solver.dt, cfg.limits.p_max
        self.obs_kind, self.k, self.act_kind = observation, memory_units, action
        self.action_bound = float(action_bound)
        self.increments = np.asarray(increments, float)
        self.episode_steps = episode_steps
        if action == "continuous":
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        else:
            self.action_space = gym.spaces.Discrete(len(self.increments))
        if observation == "errors":  # an angle error never exceeds half a turn
            self.observation_space = gym.spaces.Box(-math.pi, math.pi, shape=(memory_units + 1,), dtype=np.float32)
        else:  # tip displacement [dm] (the finger is 1 dm long), reference [rad], pressure / p_max
            self.observation_space = gym.spaces.Box(np.array([-2, -2, -math.pi, 0], np.float32),
                                                    np.array([2, 2, math.pi, 1], np.float32), dtype=np.float32)
        self.reference = None
        self._rest_tip = self.sim.observe().tip_position.copy()

    # ---- gymnasium ---------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.sim.reset()
        self.reference = random_training(int(self.np_random.integers(2**31 - 1)),
                                         duration=self.episode_steps * self.dt)
        self.t, self.u = 0, 0.0
        self.errors = np.zeros(self.k + 1)
        self.errors[0] = self.sim.observe().tip_angle - self.reference(0.0)
        return self._observation(), {"reference": self.reference.describe()["spec"]}

    def step(self, action):
        du = self._increment(action)
        self.u = min(max(self.u + du, 0.0), self.p_max)
        info = {"pressure": self.u}
        try:
            obs = self.sim.step(self.u).observation
        except StepFailedError as exc:  # the finger cannot go there: end the episode, say why
            info["failure"] = str(exc)
            return self._observation(), -1000.0 * math.pi ** 2, True, False, info
        self.t += 1
        e = obs.tip_angle - self.reference(self.t * self.dt)
        self.errors = np.roll(self.errors, 1)
        self.errors[0] = e
        reward = -1000.0 * e * e
        truncated = self.t >= self.episode_steps
        return self._observation(), float(reward), False, truncated, info

    # ---- pieces ------------------------------------------------------------------------
    def _increment(self, action) -> float:
        if self.act_kind == "discrete":
            return float(self.increments[int(action)])
        a = float(np.clip(np.asarray(action, float).reshape(-1)[0], -1.0, 1.0))
        return a * self.action_bound

    def _observation(self) -> np.ndarray:
        if self.obs_kind == "errors":
            return np.clip(self.errors, -math.pi, math.pi).astype(np.float32)
        o = self.sim.observe()
        tip = (o.tip_position - self._rest_tip) * 10.0  # decimetres: O(1) values
        ref = self.reference(self.t * self.dt)
        return np.array([tip[0], tip[1], ref, self.u / self.p_max], dtype=np.float32)
