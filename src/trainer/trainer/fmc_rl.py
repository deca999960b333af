"""FMC weights with Stable-Baselines3 (the paper's Algorithm 1, DDPG), configured, not rewritten.

The actor is SB3's own with ``net_arch`` empty: one linear layer from the error memory
[e_t ... e_{t-k}] to the action, followed by tanh, which is exactly an FMC with
a_t = action_bound * tanh(w . e + b). A callback keeps the actor of the best mean episode
reward (the paper's rule) and the result is exported as an ``fmc_weights/1`` file that the
``fmc_controller`` node loads.

    python -m trainer.fmc_rl --episodes 20 --out weights/fmc_ddpg.yaml
"""
from __future__ import annotations

import argparse
import datetime
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import DDPG
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

from fmc_controller import FiniteMemoryController, save_weights

from .envs import FingerTrackingEnv


class KeepBestActor(BaseCallback):
    """After every episode: its mean reward per step; the actor's weights when it is the best so far."""

    def __init__(self):
        super().__init__()
        self.episode_rewards: list[float] = []
        self.best_mean = -np.inf
        self.best = None
        self._sum, self._n = 0.0, 0

    def _on_step(self) -> bool:
        self._sum += float(self.locals["rewards"][0])
        self._n += 1
        if self.locals["dones"][0]:
            mean = self._sum / self._n
            self.episode_rewards.append(mean)
            self.logger.record("charts/mean_episode_reward", mean)
            if mean > self.best_mean:
                self.best_mean = mean
                linear = self.model.actor.mu[0]
                self.best = (linear.weight.detach().numpy().ravel().copy(), float(linear.bias.detach().numpy()[0]))
            self._sum, self._n = 0.0, 0
        return True


def train_fmc_ddpg(episodes: int = 20, memory_units: int = 4, action_bound: float = 2000.0, seed: int = 0,
                   env: FingerTrackingEnv | None = None, learning_starts: int = 400):
    """Train; returns (FiniteMemoryController of the best episode, the callback with the history)."""
    env = env or FingerTrackingEnv(observation="errors", memory_units=memory_units, action_bound=action_bound)
    model = DDPG("MlpPolicy", env, seed=seed, learning_starts=min(learning_starts, episodes * env.episode_steps // 2),
                 action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
                 policy_kwargs=dict(net_arch=dict(pi=[], qf=[64, 64])), verbose=0)
    keep = KeepBestActor()
    model.learn(total_timesteps=episodes * env.episode_steps, callback=keep)
    w, b = keep.best
    fmc = FiniteMemoryController(tuple(float(x) for x in w), b, "tanh", env.action_bound, env.p_max)
    return fmc, keep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m trainer.fmc_rl", description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    fmc, keep = train_fmc_ddpg(args.episodes, seed=args.seed)
    env_steps = args.episodes * 400
    save_weights(args.out, fmc, 0.05, dict(
        algorithm="FMC-DDPG (stable-baselines3 DDPG, actor net_arch [] + tanh, best mean episode reward kept)",
        seed=args.seed, training_samples=env_steps, episodes=args.episodes,
        best_mean_episode_reward=keep.best_mean, date=datetime.date.today().isoformat(),
        wall_time_s=round(time.perf_counter() - t0, 1), config=dict(memory_units=fmc.memory_units,
                                                                    action_bound=fmc.scale)))
    print(f"wrote {args.out}: best mean episode reward {keep.best_mean:.4f} after {args.episodes} episodes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
