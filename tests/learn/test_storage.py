"""Tests of rollout storage and GAE (SPEC §10)."""

from __future__ import annotations

import pytest
import torch

from leap.learn.storage import RolloutStorage, compute_gae


def test_gae_by_hand_with_termination():
    """GAE over T = 3, N = 1 with a termination at t = 1 (γ = 0.5, λ = 0.5), written out by hand.

    r = (1, 2, 3), V = (0.5, 1.0, 2.0), done = (0, 1, 0), V_T = 4.
    t = 2: δ = 3 + 0.5·4 − 2 = 3;                 A = 3
    t = 1: δ = 2 + 0 − 1 = 1 (no bootstrap);       A = 1 + 0 = 1
    t = 0: δ = 1 + 0.5·1.0 − 0.5 = 1;              A = 1 + 0.5·0.5·1 = 1.25
    R = A + V = (1.75, 2, 5).
    """
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [2.0]])
    d = torch.tensor([[False], [True], [False]])
    adv, ret = compute_gae(r, v, d, torch.tensor([4.0]), gamma=0.5, lam=0.5)
    torch.testing.assert_close(adv[:, 0], torch.tensor([1.25, 1.0, 3.0]))
    torch.testing.assert_close(ret[:, 0], torch.tensor([1.75, 2.0, 5.0]))


def test_gae_lambda_one_is_discounted_return_minus_value():
    """λ = 1, no dones: A_0 = r0 + γ r1 + γ² V_T − V_0 (γ = 0.9: 1 + 0.9 + 0.81·10 − 2 = 8)."""
    r = torch.tensor([[1.0], [1.0]])
    v = torch.tensor([[2.0], [3.0]])
    adv, _ = compute_gae(r, v, torch.zeros(2, 1, dtype=torch.bool), torch.tensor([10.0]), gamma=0.9, lam=1.0)
    assert adv[0, 0].item() == pytest.approx(8.0)
    assert adv[1, 0].item() == pytest.approx(1 + 0.9 * 10 - 3)


def test_truncation_bootstraps_with_final_obs_value_termination_does_not():
    """Storage folds γ·V(final_obs) into the reward of truncated steps only, and cuts GAE there.

    T = 1, N = 3, γ = 0.5, λ = 1, r = 1, V = 0, V(final) = 6, last V = 100 (next episode: unused):
    env 0 truncated → R = 1 + 0.5·6 = 4; env 1 terminated → R = 1; env 2 both → terminated wins → 1.
    """
    s = RolloutStorage(num_steps=1, num_envs=3, obs_shapes={"x": (2,)}, action_dim=4)
    s.add_action({"x": torch.ones(3, 2)}, torch.zeros(3, 4), torch.zeros(3), torch.zeros(3))
    s.add_outcome(
        torch.ones(3),
        torch.tensor([False, True, True]),
        torch.tensor([True, False, True]),
        torch.full((3,), 6.0),
        gamma=0.5,
    )
    s.compute_returns(torch.full((3,), 100.0), gamma=0.5, lam=1.0)
    torch.testing.assert_close(s.returns[0], torch.tensor([4.0, 1.0, 1.0]))
    assert s.dones[0].all()


def test_minibatches_partition_the_rollout():
    """Minibatches are disjoint, cover all T·N samples, and carry matching obs/actions rows."""
    t, n = 4, 3
    s = RolloutStorage(num_steps=t, num_envs=n, obs_shapes={"x": (1,)}, action_dim=4)
    for k in range(t):
        ids = torch.arange(n, dtype=torch.float32) + 10 * k
        s.add_action({"x": ids[:, None]}, ids[:, None].expand(n, 4), ids, ids)
        s.add_outcome(
            torch.zeros(n),
            torch.zeros(n, dtype=torch.bool),
            torch.zeros(n, dtype=torch.bool),
            None,
            gamma=0.9,
        )
    s.compute_returns(torch.zeros(n), gamma=0.9, lam=0.9)
    seen = []
    for mb in s.minibatches(4, torch.Generator().manual_seed(0)):
        assert mb["obs"]["x"].shape == (3, 1)
        torch.testing.assert_close(mb["obs"]["x"][:, 0], mb["actions"][:, 0])
        torch.testing.assert_close(mb["values"], mb["log_probs"])
        seen += mb["values"].tolist()
    assert sorted(seen) == sorted(
        (torch.arange(n) + 10 * torch.arange(t)[:, None]).flatten().float().tolist()
    )


def test_storage_misuse_is_reported():
    """Overfilling, computing returns early and bad GAE shapes raise clear errors."""
    s = RolloutStorage(num_steps=1, num_envs=2, obs_shapes={"x": (1,)}, action_dim=4)
    with pytest.raises(RuntimeError, match="fill it first"):
        s.compute_returns(torch.zeros(2), gamma=0.9, lam=0.9)
    s.add_action({"x": torch.zeros(2, 1)}, torch.zeros(2, 4), torch.zeros(2), torch.zeros(2))
    s.add_outcome(
        torch.zeros(2), torch.zeros(2, dtype=torch.bool), torch.zeros(2, dtype=torch.bool), None, gamma=0.9
    )
    with pytest.raises(RuntimeError, match="full"):
        s.add_action({"x": torch.zeros(2, 1)}, torch.zeros(2, 4), torch.zeros(2), torch.zeros(2))
    with pytest.raises(ValueError, match="last_values"):
        compute_gae(
            torch.zeros(2, 3),
            torch.zeros(2, 3),
            torch.zeros(2, 3, dtype=torch.bool),
            torch.zeros(2),
            gamma=0.9,
            lam=0.9,
        )
    with pytest.raises(ValueError, match="num_minibatches"):
        next(s.minibatches(3))


def test_minibatches_cover_every_sample_once_when_sizes_do_not_divide():
    """T·N = 15 samples in 4 minibatches: every sample appears exactly once (sizes 4, 4, 4, 3)."""
    t, n = 3, 5
    s = RolloutStorage(num_steps=t, num_envs=n, obs_shapes={"x": (1,)}, action_dim=4)
    s.obs["x"][:] = torch.arange(t * n, dtype=torch.float32).view(t, n, 1)
    batches = list(s.minibatches(4, torch.Generator().manual_seed(0)))
    assert sorted(len(b["obs"]["x"]) for b in batches) == [3, 4, 4, 4]
    seen = torch.cat([b["obs"]["x"][:, 0] for b in batches])
    assert sorted(seen.tolist()) == [float(i) for i in range(t * n)]


def test_gae_truncation_and_termination_in_one_rollout_by_hand():
    """T = 4, N = 1, γ = λ = 0.5: truncation at t = 1 (V(final) = 10), termination at t = 2.

    r = (1, 2, 3, 4), V = (1, 2, 3, 4), V_T = 8.
    t = 3: δ = 4 + 0.5·8 − 4 = 4;                        A = 4
    t = 2 (terminated): δ = 3 − 3 = 0, cut;              A = 0
    t = 1 (truncated): r' = 2 + 0.5·10 = 7, δ = 7 − 2 = 5, cut;  A = 5
    t = 0: δ = 1 + 0.5·2 − 1 = 1;                        A = 1 + 0.25·5 = 2.25
    R = A + V = (3.25, 7, 3, 8).
    """
    s = RolloutStorage(num_steps=4, num_envs=1, obs_shapes={"x": (1,)}, action_dim=4)
    for t in range(4):
        s.add_action({"x": torch.zeros(1, 1)}, torch.zeros(1, 4), torch.zeros(1), torch.tensor([t + 1.0]))
        s.add_outcome(
            torch.tensor([t + 1.0]),
            torch.tensor([t == 2]),
            torch.tensor([t == 1]),
            torch.tensor([10.0]) if t == 1 else None,
            gamma=0.5,
        )
    s.compute_returns(torch.tensor([8.0]), gamma=0.5, lam=0.5)
    torch.testing.assert_close(s.advantages[:, 0], torch.tensor([2.25, 5.0, 0.0, 4.0]))
    torch.testing.assert_close(s.returns[:, 0], torch.tensor([3.25, 7.0, 3.0, 8.0]))
