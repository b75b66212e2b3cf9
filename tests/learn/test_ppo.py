"""Tests of the PPO update (SPEC §10, paper Table III)."""

from __future__ import annotations

import math

import pytest
import torch

from leap.learn.policy import ActorCritic, PolicyConfig
from leap.learn.ppo import PPO, NonFiniteLossError, PPOConfig, linear_schedule
from leap.learn.storage import RolloutStorage

pytestmark = pytest.mark.usefixtures("single_thread")
SMALL = PolicyConfig(width=32, heads=4, layers=2, mlp_ratio=2, init_log_std=0.0)


def _filled_storage(pi: ActorCritic, make_obs, t: int = 4, n: int = 8) -> RolloutStorage:
    """A full rollout of random observations, actions sampled from ``pi`` and made-up rewards."""
    obs = make_obs(t * n, seed=7)
    s = RolloutStorage(
        num_steps=t, num_envs=n, obs_shapes={k: tuple(v.shape[1:]) for k, v in obs.items()}, action_dim=4
    )
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for k in range(t):
            o = {key: v[k * n : (k + 1) * n] for key, v in obs.items()}
            mean, value = pi(o)
            a = pi.sample(mean, g)
            lp, _ = pi.log_prob_entropy(mean, a)
            s.add_action(o, a, lp, value)
            reward = -(a[:, 0] - o["robot"][:, 0]).square()
            s.add_outcome(
                reward, torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool), None, gamma=0.9
            )
        s.compute_returns(pi(o)[1], gamma=0.9, lam=0.95)
    return s


def test_schedules_hit_their_endpoints():
    """lr 5e-4 → 0 and entropy 0.01 → −0.005: exact at the first and last iteration, linear between."""
    ppo = PPO(ActorCritic(variant="active", config=SMALL), PPOConfig(), num_iterations=5)
    assert ppo.schedules(0) == (5e-4, 0.01)
    lr, ent = ppo.schedules(4)
    assert lr == 0.0 and ent == pytest.approx(-0.005, abs=1e-15)
    lr, ent = ppo.schedules(2)
    assert lr == pytest.approx(2.5e-4) and ent == pytest.approx(0.0025)
    assert linear_schedule(1.0, 3.0, 0, 1) == 3.0  # a one-iteration run uses the end value
    with pytest.raises(ValueError, match="iteration"):
        linear_schedule(1.0, 0.0, 5, 5)


def test_update_sets_the_scheduled_lr(make_obs):
    """After update(iteration=k) the optimiser's lr is the schedule's value at k."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    ppo = PPO(pi, PPOConfig(epochs=1, minibatches=2), num_iterations=3)
    stats = ppo.update(_filled_storage(pi, make_obs), 1, generator=torch.Generator().manual_seed(0))
    assert ppo.optimizer.param_groups[0]["lr"] == pytest.approx(2.5e-4) == stats["lr"]
    assert stats["entropy_coef"] == pytest.approx(0.0025)
    for key in (
        "surrogate",
        "value_loss",
        "entropy",
        "approx_kl",
        "clip_fraction",
        "grad_norm",
        "explained_variance",
    ):
        assert math.isfinite(stats[key]), key
    assert stats["approx_kl"] >= 0 and 0 <= stats["clip_fraction"] <= 1


def test_ppo_decreases_loss_on_a_fixed_batch(make_obs):
    """Repeated PPO updates on one fixed rollout lower its total loss (and fit the value targets)."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    s = _filled_storage(pi, make_obs)
    ppo = PPO(
        pi, PPOConfig(epochs=1, minibatches=1, max_grad_norm=1.0, lr=1e-3, lr_final=1e-3), num_iterations=1
    )
    batch = next(s.minibatches(1, torch.Generator().manual_seed(0)))
    with torch.no_grad():
        before = ppo.losses(batch, 0.01)
    for _ in range(20):
        ppo.update(s, 0, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        after = ppo.losses(batch, 0.01)
    assert after["loss"] < before["loss"] - 1e-3
    assert after["value_loss"] < before["value_loss"]


def test_nan_loss_is_diagnosed_and_not_applied(make_obs, monkeypatch):
    """A NaN value loss raises NonFiniteLossError naming the term and iteration; parameters are untouched."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    s = _filled_storage(pi, make_obs)
    s.returns[0, 0] = math.nan
    ppo = PPO(pi, PPOConfig(epochs=1, minibatches=1, normalize_advantages=False), num_iterations=10)
    before = [p.detach().clone() for p in pi.parameters()]
    with pytest.raises(NonFiniteLossError, match=r"value loss.*iteration 3") as e:
        ppo.update(s, 3)
    assert e.value.term == "value loss" and e.value.iteration == 3
    assert all(torch.equal(a, b) for a, b in zip(before, pi.parameters(), strict=True))


def test_a_non_finite_minibatch_mid_update_stops_the_updates_on_the_device(make_obs):
    """A NaN in a later minibatch: the error names its epoch and minibatch, and the parameters,
    Adam's moments and the adaptive learning rate are exactly those after the finite minibatches
    before it (the fused optimiser skips the failed one and all later ones without a host sync)."""
    import copy
    import dataclasses
    import itertools

    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    clean = _filled_storage(pi, make_obs)
    bad = _filled_storage(pi, make_obs)
    bad.returns[1, 3] = math.nan  # flat sample 1 · 8 + 3 = 11
    perm = torch.randperm(32, generator=torch.Generator().manual_seed(5))
    failed_mb = [int(11 in chunk) for chunk in torch.tensor_split(perm, 4)].index(1)
    assert failed_mb > 0  # the seed puts the NaN after a finite minibatch
    cfg = PPOConfig(epochs=2, minibatches=4, lr_schedule="adaptive", lr=1e-3)
    a = PPO(pi, cfg, num_iterations=3)
    b = PPO(copy.deepcopy(pi), dataclasses.replace(cfg, epochs=1), num_iterations=3)
    with pytest.raises(NonFiniteLossError, match="value loss") as e:
        a.update(bad, 0, generator=torch.Generator().manual_seed(5))
    assert (e.value.epoch, e.value.minibatch) == (0, failed_mb)
    # The reference applies exactly the minibatches before the failed one, on the clean rollout.
    orig = clean.minibatch_indices
    clean.minibatch_indices = lambda n, g: itertools.islice(orig(n, g), failed_mb)
    b.update(clean, 0, generator=torch.Generator().manual_seed(5))
    for pa, pb in zip(a.params, b.params, strict=True):
        assert torch.equal(pa, pb)
        sa, sb = a.optimizer.state[pa], b.optimizer.state[pb]
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
        assert int(sa["step"]) == failed_mb
    assert a.adaptive_lr == b.adaptive_lr


def test_gradient_norm_is_clipped(make_obs):
    """The reported pre-clip grad norm may exceed 0.2, but the applied gradient's norm is ≤ 0.2."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    s = _filled_storage(pi, make_obs)
    ppo = PPO(pi, PPOConfig(epochs=1, minibatches=1), num_iterations=2)
    captured = {}
    orig = ppo.optimizer.step

    def step(*a, **k):
        captured["norm"] = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in ppo.params]))
        return orig(*a, **k)

    ppo.optimizer.step = step
    stats = ppo.update(s, 0)
    assert captured["norm"] <= 0.2 + 1e-5
    assert stats["grad_norm"] > 0


def test_clipped_surrogate_and_value_loss_by_hand():
    """Fixed forward (mean 0, std 1, a = 0), ratios (1.5, 0.5), ε = 0.2, raw advantages, by hand.

    Â = (1, 1):  max(−1.5, −1.2) = −1.2, max(−0.5, −0.8) = −0.5 → L_clip = −0.85.
    Â = (−1, −1): max(1.5, 1.2) = 1.5,   max(0.5, 0.8) = 0.8    → L_clip = 1.15.
    V_old = (0, 0), V = (1, 0.5), R = (0.5, 1): V_clip = (0.2, 0.2);
    max((0.5)², (−0.3)²) = 0.25, max((−0.5)², (−0.8)²) = 0.64 → L_V = 0.445.
    H = 4·(½ + ½·log 2π) per sample; L = L_clip + 0.5·L_V − 0.01·H.
    """
    pi = ActorCritic(variant="active", config=SMALL)
    value = torch.tensor([1.0, 0.5])
    ppo = PPO(
        pi,
        PPOConfig(normalize_advantages=False),
        num_iterations=1,
        forward=lambda obs: (torch.zeros(2, 4), value),
    )
    lp0 = -2.0 * math.log(2.0 * math.pi)  # log N(0; 0, 1) summed over 4 channels
    h = 4.0 * (0.5 + 0.5 * math.log(2.0 * math.pi))
    for adv, want in ((1.0, -0.85), (-1.0, 1.15)):
        batch = {
            "obs": {},
            "actions": torch.zeros(2, 4),
            "log_probs": torch.tensor([lp0 - math.log(1.5), lp0 - math.log(0.5)]),
            "advantages": torch.full((2,), adv),
            "values": torch.zeros(2),
            "returns": torch.tensor([0.5, 1.0]),
        }
        terms = ppo.losses(batch, entropy_coef=0.01)
        assert terms["surrogate"].item() == pytest.approx(want, abs=1e-6)
        assert terms["value_loss"].item() == pytest.approx(0.445, abs=1e-6)
        assert terms["entropy"].item() == pytest.approx(h, abs=1e-6)
        assert terms["loss"].item() == pytest.approx(want + 0.5 * 0.445 - 0.01 * h, abs=1e-6)
        assert terms["clip_fraction"].item() == pytest.approx(1.0)


def test_the_update_buffers_live_as_long_as_the_ppo(make_obs):
    """One set of device counters serves every update (a CUDA graph of the step holds their addresses;
    a storage device written "cuda" against the counters' "cuda:0" once reallocated them per update)."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    s = _filled_storage(pi, make_obs)
    ppo = PPO(pi, PPOConfig(epochs=1, minibatches=2), num_iterations=3)
    ppo.update(s, 0)
    first = ppo._run
    s.device = torch.device("cpu", 0)  # the same device, spelled unlike the counters' "cpu"
    ppo.update(s, 1)
    assert ppo._run is first and int(first.row[0]) == 2


def _to_cuda(s: RolloutStorage) -> RolloutStorage:
    """The same rollout in a storage on the CUDA device."""
    c = RolloutStorage(
        num_steps=s.num_steps,
        num_envs=s.num_envs,
        obs_shapes={k: tuple(v.shape[2:]) for k, v in s.obs.items()},
        action_dim=s.actions.shape[-1],
        device="cuda",
    )
    for k, v in s.obs.items():
        c.obs[k].copy_(v)
    for name in ("actions", "log_probs", "values", "rewards", "dones", "advantages", "returns"):
        getattr(c, name).copy_(getattr(s, name))
    return c


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("schedule", ["linear", "adaptive"])
def test_cuda_graphed_updates_equal_the_eager_ones(make_obs, schedule):
    """Three updates of 2 × 4 minibatches (3 eager warm-up steps, then the captured graph's replays):
    the same losses, learning rates and parameters as the eager path, and a NaN is caught the same way."""
    import copy

    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    storage = _to_cuda(_filled_storage(pi, make_obs))
    eager_pi, graph_pi = copy.deepcopy(pi).cuda(), copy.deepcopy(pi).cuda()
    cfg = PPOConfig(epochs=2, minibatches=4, lr_schedule=schedule)
    eager = PPO(eager_pi, cfg, num_iterations=5)
    graphed = PPO(graph_pi, cfg, num_iterations=5, cuda_graphs=True)
    with pytest.raises(ValueError, match="cuda_graphs"):
        PPO(ActorCritic(variant="active", config=SMALL), cfg, num_iterations=5, cuda_graphs=True)
    ge, gg = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    for it in range(3):
        se, sg = eager.update(storage, it, generator=ge), graphed.update(storage, it, generator=gg)
        for key in ("loss", "surrogate", "value_loss", "entropy", "approx_kl", "grad_norm", "lr_end"):
            assert sg[key] == pytest.approx(se[key], rel=1e-6, abs=1e-9), (it, key)
    assert graphed._graph is not None  # the later minibatches replayed a graph
    for a, b in zip(eager_pi.parameters(), graph_pi.parameters(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-7)
    storage.returns[0, 0] = math.nan
    with pytest.raises(NonFiniteLossError, match="value loss") as e_eager:
        eager.update(storage, 3, generator=ge)
    with pytest.raises(NonFiniteLossError, match="value loss") as e_graph:
        graphed.update(storage, 3, generator=gg)
    assert (e_graph.value.epoch, e_graph.value.minibatch) == (e_eager.value.epoch, e_eager.value.minibatch)
    for a, b in zip(eager_pi.parameters(), graph_pi.parameters(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-7)
