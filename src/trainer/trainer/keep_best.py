"""The SB3 callback of a training (`rl.TrainingRun`): its own module, imported when a training
starts, because importing SB3 (and torch) takes seconds that `trainer --help` should not pay."""
from __future__ import annotations

from typing import TYPE_CHECKING

from stable_baselines3.common.callbacks import BaseCallback

if TYPE_CHECKING:
    from .rl import TrainingRun


class KeepBest(BaseCallback):
    """After every episode: log its mean reward per step, validate, keep and write the best."""

    def __init__(self, run: "TrainingRun"):
        super().__init__()
        self.run = run
        self._sums: dict[int, float] = {}
        self._counts: dict[int, int] = {}

    def _on_step(self) -> bool:
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        for i in range(len(rewards)):  # the paper's reward, not the clipped one the agent sees
            self._sums[i] = self._sums.get(i, 0.0) + float(infos[i].get("paper_reward", rewards[i]))
            self._counts[i] = self._counts.get(i, 0) + 1
            if dones[i]:
                self.run.episode_done(self.model, self._sums[i] / self._counts[i], self.num_timesteps)
                self._sums[i], self._counts[i] = 0.0, 0
        return not self.run.stop_requested
