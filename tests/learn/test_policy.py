"""Tests of the masked Transformer actor-critic (SPEC §10)."""

from __future__ import annotations

import math

import pytest
import torch

from leap.learn import policy as P
from leap.learn.policy import ActorCritic, PolicyConfig, attention_mask

pytestmark = pytest.mark.usefixtures("single_thread")
SMALL = PolicyConfig(width=32, heads=4, layers=3, mlp_ratio=2)
PRIVILEGED = ("privileged", "gt_fine", "gt_coarse")


def _grads(pi: ActorCritic, obs: dict, which: str, seed: int = 1) -> dict[str, torch.Tensor]:
    """Gradient of a random projection of the actor mean (or the value) w.r.t. every input."""
    obs = {k: v.clone().requires_grad_(True) for k, v in obs.items()}
    mean, value = pi(obs)
    g = torch.Generator().manual_seed(seed)
    out = (mean * torch.randn(mean.shape, generator=g)).sum() if which == "actor" else value.sum()
    grads = torch.autograd.grad(out, list(obs.values()), allow_unused=True)
    return {
        k: torch.zeros_like(v) if gr is None else gr for (k, v), gr in zip(obs.items(), grads, strict=True)
    }


def test_token_layout_is_66_tokens(obs_batch):
    """The encoder sees 1 + 1 + 16 · 4 = 66 tokens of the configured width; heads give (B, 4), (B,)."""
    pi = ActorCritic(variant="active", config=SMALL)
    assert pi.tokens(obs_batch).shape == (3, 66, 32)
    mean, value = pi(obs_batch)
    assert mean.shape == (3, 4) and value.shape == (3,)
    assert mean.dtype == value.dtype == torch.float32


def test_attention_mask_by_hand():
    """Mask rows: [CLS]/BM never see [CRITIC]; they see GT only for gt; [CRITIC] sees all; GT never sees [CRITIC]."""
    for variant in P.VARIANTS:
        m = attention_mask(variant)
        assert m.shape == (66, 66) and m.dtype == torch.bool
        assert m[1].all()  # [CRITIC] attends everything
        assert not m[torch.arange(66) != 1, 1].any()  # nobody else attends [CRITIC]
        actor = [0, *range(2, 34)]
        gt = list(range(34, 66))
        assert m[actor][:, actor].all()
        assert m[gt][:, [0, *range(2, 66)]].all()
        assert bool(m[actor][:, gt].all()) == (variant == "gt")
        assert not m[actor][:, gt].any() or variant == "gt"
    # counts: active actor rows see 1 + 32 = 33 keys; gt actor rows see 65
    assert attention_mask("active")[0].sum() == 33 and attention_mask("gt")[0].sum() == 65


@pytest.mark.parametrize("variant", ["passive", "sweep", "active"])
def test_actor_has_exactly_zero_gradient_wrt_privileged_inputs(variant, make_obs):
    """Actor output: gradient w.r.t. privileged vector and GT maps is exactly 0; the critic's is not."""
    torch.manual_seed(0)
    pi = ActorCritic(variant=variant, config=SMALL)
    obs = make_obs(4, seed=3)
    ga = _grads(pi, obs, "actor")
    for k in PRIVILEGED:
        assert torch.equal(ga[k], torch.zeros_like(ga[k])), k
    for k in ("robot", "bm_fine", "bm_coarse"):
        assert ga[k].abs().sum() > 0, k  # the actor does read its own inputs
    gc = _grads(pi, obs, "critic")
    for k in (*PRIVILEGED, "robot", "bm_fine"):
        assert gc[k].abs().sum() > 0, k  # [CRITIC] attends everything


def test_gt_actor_reads_gt_maps_but_never_critic_token(make_obs):
    """gt variant: the actor's gradient w.r.t. the privileged vector is exactly 0, w.r.t. GT maps it is not."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="gt", config=SMALL)
    ga = _grads(pi, make_obs(4, seed=4), "actor")
    assert torch.equal(ga["privileged"], torch.zeros_like(ga["privileged"]))
    assert ga["gt_fine"].abs().sum() > 0 and ga["gt_coarse"].abs().sum() > 0


@pytest.mark.parametrize("variant", ["active", "gt"])
def test_actor_output_bitwise_unchanged_by_privileged_inputs(variant, make_obs):
    """Replacing the privileged inputs (and GT maps unless gt) leaves the actor mean bit-identical."""
    torch.manual_seed(0)
    pi = ActorCritic(variant=variant, config=SMALL)
    a, b = make_obs(5, seed=1), make_obs(5, seed=2)
    swapped = dict(a, privileged=b["privileged"] * 100)
    if variant != "gt":
        swapped.update(gt_fine=b["gt_fine"], gt_coarse=b["gt_coarse"])
    with torch.no_grad():
        m1, v1 = pi(a)
        m2, v2 = pi(swapped)
    assert torch.equal(m1, m2)
    assert not torch.equal(v1, v2)


@pytest.mark.parametrize("variant", ["active", "gt", "passive"])
def test_actor_only_path_matches_full_forward(variant, make_obs):
    """act_deterministic (actor tokens only, no privileged entries needed) equals forward's mean."""
    torch.manual_seed(0)
    pi = ActorCritic(variant=variant, config=SMALL)
    obs = make_obs(6, seed=5)
    with torch.no_grad():
        full = pi(obs)[0]
        keep = (
            ("robot", "bm_fine", "bm_coarse", "gt_fine", "gt_coarse")
            if variant == "gt"
            else ("robot", "bm_fine", "bm_coarse")
        )
        part = pi.act_deterministic({k: obs[k] for k in keep})
    torch.testing.assert_close(part, full, rtol=1e-5, atol=1e-6)


def test_passive_masks_camera_channels_in_log_prob_and_entropy():
    """Passive: mean/sample are 0 on pan/tilt; log-prob and entropy sum the 2 body channels (by hand)."""
    pi = ActorCritic(variant="passive", config=SMALL)
    with torch.no_grad():
        pi.log_std.copy_(torch.tensor([math.log(0.5), 0.0, 3.0, 3.0]))
    mean = torch.tensor([[0.2, -0.1, 0.0, 0.0]])
    act = torch.tensor([[0.7, 0.9, 5.0, -5.0]])
    lp, ent = pi.log_prob_entropy(mean, act)
    c = 0.5 * math.log(2 * math.pi)
    # channel 0: z = (0.7 − 0.2)/0.5 = 1 → −0.5 − log 0.5 − c; channel 1: z = 1 → −0.5 − 0 − c
    want_lp = (-0.5 - math.log(0.5) - c) + (-0.5 - c)
    want_ent = (0.5 + c + math.log(0.5)) + (0.5 + c)
    assert lp.item() == pytest.approx(want_lp, abs=1e-6)
    assert ent.item() == pytest.approx(want_ent, abs=1e-6)
    s = pi.sample(torch.zeros(10, 4), torch.Generator().manual_seed(0))
    assert torch.equal(s[:, 2:], torch.zeros(10, 2)) and s[:, :2].abs().sum() > 0
    active = ActorCritic(
        variant="active", config=PolicyConfig(width=32, heads=4, layers=3, mlp_ratio=2, init_log_std=0.0)
    )
    lp4, _ = active.log_prob_entropy(torch.zeros(1, 4), torch.ones(1, 4))
    assert lp4.item() == pytest.approx(4 * (-0.5 - c), abs=1e-6)


def test_scale_belief_log1p_counts_only():
    """Belief scaling keeps μ̂, σ̂ and maps counts n ↦ log1p(n) (e.g. e − 1 ↦ 1)."""
    bm = torch.zeros(1, 5, 32, 32)
    bm[:, 0], bm[:, 1], bm[:, 2], bm[:, 3], bm[:, 4] = -0.3, 0.7, math.e - 1, 0.0, 3.0
    out = P.scale_belief(bm)
    torch.testing.assert_close(out[0, :, 0, 0], torch.tensor([-0.3, 0.7, 1.0, 0.0, math.log(4.0)]))


def test_bf16_autocast_forward_close_to_fp32(obs_batch):
    """Under bf16 autocast the outputs stay float32 and near the fp32 ones."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    with torch.no_grad():
        m32, v32 = pi(obs_batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            m16, v16 = pi(obs_batch)
    assert m16.dtype == torch.float32
    torch.testing.assert_close(m16, m32, atol=0.05, rtol=0.05)
    torch.testing.assert_close(v16, v32, atol=0.1, rtol=0.1)


def test_bad_inputs_are_named(obs_batch):
    """validate_obs names a missing entry or a wrong shape; bad configs name the field."""
    with pytest.raises(ValueError, match="privileged"):
        P.validate_obs({k: v for k, v in obs_batch.items() if k != "privileged"})
    with pytest.raises(ValueError, match=r"bm_fine.*\(B, 5, 32, 32\)"):
        P.validate_obs(dict(obs_batch, bm_fine=torch.zeros(3, 4, 32, 32)))
    assert P.validate_obs(obs_batch) == 3
    with pytest.raises(ValueError, match="heads"):
        PolicyConfig(width=30, heads=4)
    with pytest.raises(ValueError, match="variant"):
        attention_mask("oracle")


def test_patch_embedding_equals_strided_conv(obs_batch):
    """The GEMM patch embedding equals Conv2d(kernel 8, stride 8) with patches in row-major order."""
    torch.manual_seed(0)
    pi = ActorCritic(variant="active", config=SMALL)
    x = obs_batch["bm_fine"]
    want = pi.embed_bm_fine(x).flatten(2).transpose(1, 2)
    torch.testing.assert_close(pi._patches(pi.embed_bm_fine, x), want, rtol=1e-5, atol=1e-5)
