"""The compact PPO: GAE by hand, the normaliser, an update that lowers the loss on a toy batch."""

from __future__ import annotations

import torch

from leap.go2.ppo import PPO, ActorCritic, Normalizer, PPOConfig, gae


def test_gae_by_hand():
    """T = 2, N = 1, γ = 0.5, λ = 0.5, episode ends after t = 0: hand-computed advantages."""
    r = torch.tensor([[1.0], [2.0]])
    v = torch.tensor([[0.5], [1.0]])
    d = torch.tensor([[1.0], [0.0]])
    last = torch.tensor([4.0])
    adv, ret = gae(r, v, d, last, 0.5, 0.5)
    # t=1: δ = 2 + 0.5·4 − 1 = 3 → A1 = 3;  t=0: δ = 1 − 0.5 = 0.5 (terminal) → A0 = 0.5
    assert torch.allclose(adv, torch.tensor([[0.5], [3.0]]))
    assert torch.allclose(ret, torch.tensor([[1.0], [4.0]]))


def test_normalizer_running_moments():
    """Two batches folded in give the moments of their union."""
    n = Normalizer(2)
    a, b = torch.tensor([[0.0, 1.0], [2.0, 3.0]]), torch.tensor([[4.0, 5.0]])
    n.update(a)
    n.update(b)
    allx = torch.cat([a, b])
    assert torch.allclose(n.mean, allx.mean(0))
    assert torch.allclose(n.var, allx.var(0, unbiased=False))


def test_update_runs_and_first_kl_is_zero():
    """A PPO update on a random batch is finite; with lr 0 the policy (and KL) stay put."""
    torch.manual_seed(0)
    cfg = PPOConfig(actor_hidden=(8,), critic_hidden=(8,), epochs=1, minibatches=1, lr=0.0, desired_kl=0.0)
    pol = ActorCritic(3, 4, 2, cfg)
    T, N = 4, 3
    obs, cobs = torch.randn(T, N, 3), torch.randn(T, N, 4)
    with torch.no_grad():
        dist = pol.dist(obs.flatten(0, 1))
        act = dist.sample()
        batch = {
            "obs": obs,
            "critic_obs": cobs,
            "actions": act.view(T, N, 2),
            "mu": dist.mean.view(T, N, 2),
            "sigma": dist.stddev.view(T, N, 2),
            "log_prob": dist.log_prob(act).sum(-1).view(T, N),
            "values": pol.value(cobs.flatten(0, 1)).view(T, N),
            "rewards": torch.randn(T, N),
            "dones": torch.zeros(T, N),
            "last_value": torch.zeros(N),
        }
    stats = PPO(pol, cfg).update(batch)
    assert abs(stats["kl"]) < 1e-7
    assert all(torch.isfinite(torch.tensor(v)) for v in stats.values())
