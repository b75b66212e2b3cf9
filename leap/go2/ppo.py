"""A compact PPO for π_loco (rsl_rl's OnPolicyRunner recipe, written out in ~200 lines).

Why not ``rsl-rl-lib`` itself: its current releases take observations as a ``TensorDict`` from a
``VecEnv`` subclass and pull in ``tensordict``/``onnx``/``GitPython``; the dev box is CPU-only with no
extra packages, and the algorithm is small. The hyper-parameters are rsl_rl's defaults for legged
robots (IsaacLab ``UnitreeGo2RoughPPORunnerCfg``): γ = 0.99, λ = 0.95, clip 0.2, 5 epochs × 4
mini-batches, value loss coef 1.0 (clipped), entropy 0.01, Adam lr 1e−3 with the adaptive-KL
schedule (target KL 0.01), grad-norm clip 1.0, initial action std 1.0, ELU MLPs [512, 256, 128].
Time-outs are bootstrapped as in rsl_rl: r_t += γ · V(s_t) when the episode was truncated.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """PPO hyper-parameters (rsl_rl defaults)."""

    steps_per_env: int = 24
    """Rollout length per environment per iteration."""
    epochs: int = 5
    """Passes over each rollout."""
    minibatches: int = 4
    """Mini-batches per epoch."""
    gamma: float = 0.99
    """Discount γ."""
    lam: float = 0.95
    """GAE λ."""
    clip: float = 0.2
    """Ratio clip ε (also the value clip)."""
    value_coef: float = 1.0
    """Value-loss weight."""
    entropy_coef: float = 0.01
    """Entropy bonus weight."""
    lr: float = 1e-3
    """Initial Adam learning rate."""
    desired_kl: float = 0.01
    """Adaptive schedule: lr ÷ 1.5 when KL > 2·target, × 1.5 when KL < target/2 (bounds 1e−5 … 1e−2)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    init_std: float = 1.0
    """Initial action standard deviation."""
    actor_hidden: tuple[int, ...] = (512, 256, 128)
    """Actor MLP widths."""
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    """Critic MLP widths."""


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
    """Gaussian actor (state-independent log-std) and an asymmetric critic."""

    def __init__(self, obs_dim: int, critic_dim: int, act_dim: int, cfg: PPOConfig) -> None:
        super().__init__()
        self.actor = Actor(obs_dim, act_dim, cfg.actor_hidden)
        self.critic_norm = Normalizer(critic_dim)
        self.critic = mlp(critic_dim, cfg.critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(torch.log(torch.tensor(cfg.init_std)))))

    def dist(self, obs: Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.actor(obs), self.log_std.exp().expand(obs.shape[0], -1))

    def value(self, critic_obs: Tensor) -> Tensor:
        """V(s), (B,)."""
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)


def gae(
    rewards: Tensor, values: Tensor, dones: Tensor, last_value: Tensor, gamma: float, lam: float
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation.

    Args:
        rewards, values, dones: (T, N); ``dones`` 1 where the episode ended after step t.
        last_value: V(s_T), (N,).

    Returns:
        (advantages, returns), each (T, N):
        δ_t = r_t + γ (1 − d_t) V(s_{t+1}) − V(s_t);  A_t = δ_t + γ λ (1 − d_t) A_{t+1};  R_t = A_t + V(s_t).
    """
    t_len = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(t_len)):
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * nonterminal * next_value - values[t]
        next_adv = delta + gamma * lam * nonterminal * next_adv
        adv[t] = next_adv
        next_value = values[t]
    return adv, adv + values


class PPO:
    """Rollout storage + update for :class:`ActorCritic`."""

    def __init__(self, policy: ActorCritic, cfg: PPOConfig) -> None:
        self.policy, self.cfg = policy, cfg
        self.lr = cfg.lr
        # Two groups: the adaptive-KL schedule steers the actor only; the critic keeps ``cfg.lr``. (With
        # normalised inputs the KL target pins the actor's lr near 1e−5, which starved the critic when
        # both shared it — measured on the 2-core box, docs/go2.md.)
        actor_params = [*policy.actor.parameters(), policy.log_std]
        self.optimizer = torch.optim.Adam(
            [
                {"params": actor_params, "lr": self.lr},
                {"params": list(policy.critic.parameters()), "lr": cfg.lr},
            ]
        )

    def update(self, batch: dict[str, Tensor]) -> dict[str, float]:
        """One PPO update on a rollout.

        Args:
            batch: ``obs`` (T, N, D), ``critic_obs`` (T, N, Dc), ``actions``, ``mu``, ``sigma`` (the
                acting distribution's mean and std) (T, N, A), ``log_prob``, ``values``, ``rewards``,
                ``dones`` (T, N), and ``last_value`` (N,).

        Returns:
            Mean losses and diagnostics.
        """
        cfg = self.cfg
        adv, ret = gae(
            batch["rewards"], batch["values"], batch["dones"], batch["last_value"], cfg.gamma, cfg.lam
        )
        flat = {
            k: batch[k].flatten(0, 1)
            for k in ("obs", "critic_obs", "actions", "log_prob", "values", "mu", "sigma")
        }
        adv, ret = adv.flatten(), ret.flatten()
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        total = adv.shape[0]
        mb = max(1, total // cfg.minibatches)
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0}
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(total, device=adv.device)
            for start in range(0, total, mb):
                i = perm[start : start + mb]
                dist = self.policy.dist(flat["obs"][i])
                logp = dist.log_prob(flat["actions"][i]).sum(-1)
                logratio = logp - flat["log_prob"][i]
                ratio = logratio.exp()
                with torch.no_grad():
                    # Analytic KL(old ‖ new) of diagonal Gaussians (rsl_rl):
                    # Σ log(σ_n/σ_o) + (σ_o² + (μ_o − μ_n)²) / (2 σ_n²) − ½, averaged over the batch.
                    mu_o, sd_o, mu_n, sd_n = flat["mu"][i], flat["sigma"][i], dist.mean, dist.stddev
                    kl = (
                        (torch.log(sd_n / sd_o) + (sd_o**2 + (mu_o - mu_n) ** 2) / (2 * sd_n**2) - 0.5)
                        .sum(-1)
                        .mean()
                    )
                    if cfg.desired_kl > 0:
                        if kl > 2 * cfg.desired_kl:
                            self.lr = max(1e-5, self.lr / 1.5)
                        elif kl < 0.5 * cfg.desired_kl:
                            self.lr = min(1e-2, self.lr * 1.5)
                        self.optimizer.param_groups[0]["lr"] = self.lr
                a = adv[i]
                policy_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
                v = self.policy.value(flat["critic_obs"][i])
                v_old = flat["values"][i]
                v_clipped = v_old + (v - v_old).clamp(-cfg.clip, cfg.clip)
                value_loss = torch.max((v - ret[i]) ** 2, (v_clipped - ret[i]) ** 2).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"non-finite PPO loss {loss.item()}")
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                for k, val in (
                    ("policy_loss", policy_loss),
                    ("value_loss", value_loss),
                    ("entropy", entropy),
                    ("kl", kl),
                ):
                    stats[k] += float(val.detach())
                count += 1
        return {k: v / count for k, v in stats.items()} | {
            "lr": self.lr,
            "action_std": float(self.policy.log_std.detach().exp().mean()),
        }
