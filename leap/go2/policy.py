"""π_loco's networks (§13): MLP actor-critic with running observation normalisers (rsl_rl's layout).

The PPO update is :class:`leap.learn.ppo.PPO`, shared with navigation; :class:`ActorCritic` provides
the interface it needs (module docstring of :mod:`leap.learn.ppo`) on the observation dict
``{"actor": (B, 66), "critic": (B, 190)}``. :class:`Actor` alone (normaliser + MLP) is the deployable
policy that ``train-loco`` exports. Defaults are rsl_rl's for legged robots (IsaacLab
``UnitreeGo2RoughPPORunnerCfg``): ELU MLPs [512, 256, 128], initial action std 1.0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn


@dataclass(frozen=True, kw_only=True)
class PolicyConfig:
    """Network sizes and the initial exploration noise."""

    actor_hidden: tuple[int, ...] = (512, 256, 128)
    """Actor MLP widths."""
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    """Critic MLP widths."""
    init_std: float = 1.0
    """Initial action standard deviation."""


def mlp(inp: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    """ELU MLP ``inp → hidden… → out``."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ELU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


class Normalizer(nn.Module):
    """Running mean/variance observation normaliser (rsl_rl's EmpiricalNormalization), (D,) buffers."""

    def __init__(self, dim: int, eps: float = 1e-2) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def update(self, x: Tensor) -> None:
        """Fold a batch (B, D) into the statistics (Chan et al. parallel update)."""
        b = x.shape[0]
        mean, var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + b
        delta = mean - self.mean
        self.mean += delta * (b / total).float()
        self.var = (
            self.var * (self.count / total).float()
            + var * (b / total).float()
            + delta**2 * (self.count * b / total**2).float()
        )
        self.count = total

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / torch.sqrt(self.var + self.eps)


class Actor(nn.Module):
    """Deterministic π_loco for deployment: normalise → MLP → joint-position action (N, 12)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.norm = Normalizer(obs_dim)
        self.net = mlp(obs_dim, hidden, act_dim)

    def forward(self, obs: Tensor) -> Tensor:
        return self.net(self.norm(obs))


class ActorCritic(nn.Module):
    """Gaussian actor (state-independent log-std) and an asymmetric critic.

    Normalisers are not updated here: ``train-loco`` folds each rollout into them after its PPO update,
    so a rollout and its update see the same statistics.
    """

    def __init__(self, obs_dim: int, critic_dim: int, act_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.actor = Actor(obs_dim, act_dim, cfg.actor_hidden)
        self.critic_norm = Normalizer(critic_dim)
        self.critic = mlp(critic_dim, cfg.critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(cfg.init_std)))
        self.register_buffer("action_mask", torch.ones(act_dim, dtype=torch.bool), persistent=False)

    def forward(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """``(mean action (B, A), V(s) (B,))`` of ``{"actor": (B, 66), "critic": (B, 190)}``."""
        return self.actor(obs["actor"]), self.value(obs["critic"])

    def value(self, critic_obs: Tensor) -> Tensor:
        """V(s), (B,)."""
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)

    def std(self) -> Tensor:
        """Action standard deviation, (A,)."""
        return self.log_std.exp()

    def dist(self, obs: Tensor) -> torch.distributions.Normal:
        """The acting Gaussian of actor observations (B, 66)."""
        return torch.distributions.Normal(self.actor(obs), self.std().expand(obs.shape[0], -1))

    def log_prob_entropy(self, mean: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """``(log π(a|s), entropy)``, each (B,), summed over the action channels."""
        d = torch.distributions.Normal(mean, self.std().expand_as(mean), validate_args=False)
        return d.log_prob(actions).sum(-1), d.entropy().sum(-1)

    def project_log_std_(self) -> None:
        """The log-std is unbounded: nothing to project after an optimiser step."""

    def optimizer_groups(self) -> list[tuple[list[nn.Parameter], bool]]:
        """Two parameter groups for :class:`leap.learn.ppo.PPO`: the actor and its log-std, whose learning
        rate follows the schedule, and the critic, which keeps the configured rate. (With normalised
        inputs the KL-adaptive schedule pinned a shared learning rate near 1e−5 and starved the critic:
        measured on the 2-core box, docs/go2.md.)"""
        return [([*self.actor.parameters(), self.log_std], True), (list(self.critic.parameters()), False)]
