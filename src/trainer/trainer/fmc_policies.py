"""The paper's FMC actors in Stable-Baselines3: its own policies, configured by subclassing, not rewritten.

- **No bias.** The FMC is a weighted sum of errors (Sec. 4). A bias in an increment law is a
  constant ramp of the pressure that forces a steady error of -b / sum(w); the actor's bias is
  set to 0 and frozen (``freeze_actor_bias``).
- **The actor sees the errors, the critic may see more.** With ``critic_inputs = "context"`` the
  observation is [e_t ... e_{t-k}, theta_t, theta^r_t, theta^r_{t+1}, u_{t-1} / p_max]
  (``envs.CONTEXT``); the actor's features extractor keeps the k + 1 errors only, so the actor
  stays an FMC while the critic can tell a rising reference from a falling one and a saturated
  pressure from a free one (an actor-critic's critic may see any state; only the actor is deployed).
- **Two learning rates, the actor's delayed.** SB3 sets every optimiser to one schedule at each
  update; these algorithms set the actor's to its own rate after that (a practitioner's 1e-4 /
  1e-3), and to 0 until the critic has seen ``actor_delay`` samples of the initial actor.
- **Warm-up by the actor.** Before learning starts, SB3 draws uniform random actions; for an
  increment that is bang-bang data. These algorithms act with the initial actor (the PI) and the
  exploration noise instead.
- **FMC-DQN's single layer of sigmoid scores.** Q(e, f_j) = sigmoid(W_j . e + b_j): the
  paper's Algorithm 2 with its sigmoid, one layer. A sigmoid holds returns in (0, 1) only, so the
  training's reward is normalised into [0, 1 - gamma] (``envs.FingerTrackingEnv``'s
  ``reward_scale``/``reward_shift``); the argmax, hence the exported controller, is that of W e + b.
"""
from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3 import DDPG, DQN, SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.dqn.policies import DQNPolicy
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy

from .envs import CONTEXT


class ErrorsOnly(BaseFeaturesExtractor):
    """The first k + 1 entries of a context observation: the FMC's error memory."""

    def __init__(self, observation_space: spaces.Box):
        taps = int(observation_space.shape[0]) - CONTEXT
        if taps < 1:
            raise ValueError(f"a context observation has k + 1 errors and {CONTEXT} more entries; got "
                             f"{observation_space.shape[0]} entries")
        super().__init__(observation_space, taps)
        self.taps = taps

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations[..., :self.taps]


def _errors_only_actor(policy, actor_class):
    kwargs = policy._update_features_extractor(policy.actor_kwargs, ErrorsOnly(policy.observation_space))
    return actor_class(**kwargs).to(policy.device)


class FmcTD3Policy(TD3Policy):
    """DDPG's policy with an actor over the errors only (the critic sees the whole observation)."""

    def make_actor(self, features_extractor=None):
        from stable_baselines3.td3.policies import Actor

        return _errors_only_actor(self, Actor)


class FmcSACPolicy(SACPolicy):
    """SAC's policy with an actor over the errors only (the critics see the whole observation)."""

    def make_actor(self, features_extractor=None):
        from stable_baselines3.sac.policies import Actor

        return _errors_only_actor(self, Actor)


class SigmoidScoresPolicy(DQNPolicy):
    """DQN's policy whose Q-network ends in a sigmoid: with net_arch [], the paper's single layer."""

    def make_q_net(self):
        net = super().make_q_net()
        net.q_net = torch.nn.Sequential(*net.q_net, torch.nn.Sigmoid())
        return net


class _ActorRate:
    """Keeps the actor's optimiser at ``actor_learning_rate`` (the critic's follows the schedule), and
    at 0 for the first ``actor_delay`` samples: until the critic has learnt the initial actor's
    values, its gradient points anywhere, and the first updates would undo the PI the actor starts as."""

    actor_learning_rate: float | None = None
    actor_delay: int = 0

    def _update_learning_rate(self, optimizers) -> None:
        super()._update_learning_rate(optimizers)
        if self.actor_learning_rate is not None:
            rate = self.actor_learning_rate if self.num_timesteps >= self.actor_delay else 0.0
            for group in self.actor.optimizer.param_groups:
                group["lr"] = rate
            self.logger.record("train/actor_learning_rate", rate)


class _ActorWarmup:
    """Acts with the (initial) actor plus noise before learning starts, not uniformly at random: with
    an increment action, SB3's uniform warm-up is bang-bang data of +-action_bound a step."""

    warmup_with_actor: bool = True

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        return super()._sample_action(0 if self.warmup_with_actor else learning_starts, action_noise, n_envs)


class FmcDQN(_ActorWarmup, DQN):
    """SB3's DQN acting epsilon-greedily with its initial Q-network before learning starts (its own
    warm-up is uniform random increments)."""


class FmcDDPG(_ActorRate, _ActorWarmup, DDPG):
    """SB3's DDPG with its own actor learning rate and an actor's warm-up."""


class FmcSAC(_ActorRate, _ActorWarmup, SAC):
    """SB3's SAC with its own actor learning rate and an actor's warm-up."""


def actor_layer(model) -> torch.nn.Linear:
    """The FMC's one linear layer inside a DDPG or SAC actor."""
    mu = model.actor.mu  # DDPG: Sequential(Linear, Tanh); SAC: the Linear mean (squashed by tanh after)
    return mu[0] if isinstance(mu, torch.nn.Sequential) else mu


def freeze_actor_bias(model) -> None:
    """The actor's bias at 0 and out of training (and its target's, for DDPG)."""
    actors = [model.actor] + ([model.actor_target] if getattr(model, "actor_target", None) is not None else [])
    for actor in actors:
        mu = actor.mu
        layer = mu[0] if isinstance(mu, torch.nn.Sequential) else mu
        with torch.no_grad():
            layer.bias.zero_()
        layer.bias.requires_grad_(False)


def set_initial_log_std(model, log_std: float) -> None:
    """SAC's actor starts with the standard deviation exp(log_std) in every state. Without gSDE, SB3
    ignores ``log_std_init`` and gives its actor a log-std layer of PyTorch's uniform draw over the
    observation: a std of about 0.6-1.6 action bounds (5-13 kPa increments a step at 8 kPa), and
    a different one for every error, so the first episodes were bang-bang (docs/training.md)."""
    layer = model.actor.log_std
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.fill_(float(log_std))


def set_scores_from_taps(model, taps, increments, action_bound: float) -> None:
    """FMC-DQN's single layer set so that its greedy increment is the linear FMC ``taps``'s (in the
    actor's units) rounded to the nearest of ``increments``: with z = taps . e and f_j = increment_j /
    action_bound, the score f_j z - f_j^2 / 2 is largest for the f_j nearest z, and the sigmoid keeps
    that order. Taps of 0 hold the pressure (the increment 0)."""
    layers = [m for m in model.q_net.q_net if isinstance(m, torch.nn.Linear)]
    if len(layers) != 1:
        raise ValueError(f"scores from taps need FMC-DQN's single layer; this Q-network has {len(layers)} layers")
    layer = layers[0]
    f = torch.as_tensor([x / action_bound for x in increments], dtype=layer.weight.dtype)
    taps = torch.as_tensor(list(taps), dtype=layer.weight.dtype)
    if layer.weight.shape != (len(f), len(taps)):
        raise ValueError(f"the Q-network's layer is {tuple(layer.weight.shape)}, the taps and increments give "
                         f"({len(f)}, {len(taps)})")
    with torch.no_grad():
        layer.weight.copy_(f[:, None] * taps[None, :])
        layer.bias.copy_(-0.5 * f ** 2)
    model.q_net_target.load_state_dict(model.q_net.state_dict())


def set_actor_taps(model, taps) -> None:
    """The actor's weights (in its own units: per error_unit, over action_bound) set to ``taps``."""
    layer = actor_layer(model)
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor([list(taps)], dtype=layer.weight.dtype))
    if getattr(model, "actor_target", None) is not None:
        model.actor_target.load_state_dict(model.actor.state_dict())
