"""π_loco's networks on the shared PPO: the normaliser, the PPO interface, the actor-only schedule and
the time-out bootstrap of train-loco's rollouts."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from leap.go2.policy import ActorCritic, Normalizer, PolicyConfig
from leap.go2.train import loco_ppo, preset, train
from leap.learn.ppo import PPO, NonFiniteLossError
from leap.learn.storage import RolloutStorage


def test_normalizer_running_moments():
    """Two batches folded in give the moments of their union."""
    n = Normalizer(2)
    a, b = torch.tensor([[0.0, 1.0], [2.0, 3.0]]), torch.tensor([[4.0, 5.0]])
    n.update(a)
    n.update(b)
    allx = torch.cat([a, b])
    assert torch.allclose(n.mean, allx.mean(0))
    assert torch.allclose(n.var, allx.var(0, unbiased=False))


def _rollout(pol: ActorCritic, T: int = 4, N: int = 3, *, reward_scale: float = 1.0) -> RolloutStorage:
    torch.manual_seed(0)
    st = RolloutStorage(num_steps=T, num_envs=N, obs_shapes={"actor": (3,), "critic": (4,)}, action_dim=2)
    with torch.no_grad():
        for _ in range(T):
            obs = {"actor": torch.randn(N, 3), "critic": torch.randn(N, 4)}
            dist = pol.dist(obs["actor"])
            act = dist.sample()
            st.add_action(obs, act, dist.log_prob(act).sum(-1), pol.value(obs["critic"]))
            st.add_outcome(
                torch.randn(N) * reward_scale,
                torch.zeros(N, dtype=torch.bool),
                torch.zeros(N, dtype=torch.bool),
                None,
                gamma=0.99,
            )
        st.compute_returns(torch.zeros(N), gamma=0.99, lam=0.95)
    return st


def test_ppo_interface_and_first_ratio():
    """On leap.learn.ppo.PPO: the update is finite; the first minibatch's ratio is exactly 1 (approx-KL 0
    with one minibatch and lr 0); log_prob_entropy is the Gaussian's."""
    pol = ActorCritic(3, 4, 2, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,)))
    mean, value = pol({"actor": torch.zeros(5, 3), "critic": torch.zeros(5, 4)})
    assert mean.shape == (5, 2) and value.shape == (5,) and pol.action_mask.all()
    lp, ent = pol.log_prob_entropy(mean, mean)
    d = pol.dist(torch.zeros(5, 3))
    torch.testing.assert_close(lp, d.log_prob(mean).sum(-1))
    torch.testing.assert_close(ent, d.entropy().sum(-1))
    ppo = PPO(pol, loco_ppo(epochs=1, minibatches=1, lr=1e-12), num_iterations=1)
    stats = ppo.update(_rollout(pol), 0)
    assert abs(stats["approx_kl"]) < 1e-9 and stats["clip_fraction"] == 0.0
    assert all(torch.isfinite(torch.tensor(v)) for k, v in stats.items() if k != "explained_variance")


def test_adaptive_lr_steers_the_actor_only():
    """The KL-adaptive schedule moves the actor's learning rate; the critic keeps the configured 1e−3."""
    pol = ActorCritic(3, 4, 2, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,)))
    ppo = PPO(pol, loco_ppo(epochs=3, minibatches=2, lr=1e-3), num_iterations=1)
    assert ppo.scheduled_groups == [0] and len(ppo.optimizer.param_groups) == 2
    stats = ppo.update(_rollout(pol, reward_scale=100.0), 0)
    actor_lr, critic_lr = (g["lr"] for g in ppo.optimizer.param_groups)
    assert critic_lr == 1e-3 and actor_lr == ppo.adaptive_lr == stats["lr_end"] and actor_lr != 1e-3


def test_non_finite_loss_is_the_named_error():
    """A NaN in the rollout raises leap.learn.ppo.NonFiniteLossError, as on the navigation side."""
    pol = ActorCritic(3, 4, 2, PolicyConfig(actor_hidden=(8,), critic_hidden=(8,)))
    st = _rollout(pol)
    st.returns[0, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match="value loss"):
        PPO(pol, loco_ppo(epochs=1, minibatches=1), num_iterations=1).update(st, 0)


def test_time_out_bootstraps_from_the_final_observation(tmp_path, monkeypatch):
    """train-loco adds γ·V(final critic obs) to the reward of a time-out step and nothing to a fall's:
    the navigation rule (leap.learn.storage)."""
    seen = []
    real = RolloutStorage.add_outcome

    def spy(self, rewards, terminated, truncated, final_values, *, gamma):
        seen.append((rewards.clone(), terminated.clone(), truncated.clone(), final_values.clone(), gamma))
        real(self, rewards, terminated, truncated, final_values, gamma=gamma)
        seen[-1] = (*seen[-1], self.rewards[self.step - 1].clone())

    monkeypatch.setattr(RolloutStorage, "add_outcome", spy)
    cfg = preset("smoke", out=str(tmp_path / "run"))
    cfg = dataclasses.replace(
        cfg, env=dataclasses.replace(cfg.env, episode_s=0.1)
    )  # a time-out every 5 steps
    train(cfg)
    ends = [s for s in seen if s[2].any()]
    assert ends, "no time-out in the rollout"
    for reward, term, trunc, final_v, gamma, stored in seen:
        boot = trunc & ~term
        torch.testing.assert_close(stored, reward.float() + gamma * torch.where(boot, final_v, 0.0))
