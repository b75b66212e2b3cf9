"""The masked Transformer actor-critic of LEAP (SPEC §10).

One encoder serves actor and critic. The asymmetric split lives entirely in the attention mask:

* token 0 ``[CLS]`` = linear(robot state, 33) — the actor reads its output;
* token 1 ``[CRITIC]`` = linear(privileged vector, 110) — the critic reads its output;
* tokens 2..17 / 18..33: 16 fine + 16 coarse belief-map (BM) patches (Conv2d 5 → width, kernel 8,
  stride 8 on the 32 × 32 views);
* tokens 34..49 / 50..65: 16 fine + 16 coarse ground-truth (GT) patches (Conv2d 2 → width), with
  their own projection weights.

Attention mask (True = may attend), rows = queries:

============  =====  ========  ====  =================
query \\ key  [CLS]  [CRITIC]  BM    GT
============  =====  ========  ====  =================
[CLS], BM     yes    never     yes   only variant "gt"
[CRITIC]      yes    yes       yes   yes
GT            yes    never     yes   yes
============  =====  ========  ====  =================

Why no leak is possible: apart from attention, every operation (LayerNorm, MLP, residual adds,
patch projections) acts on one token at a time. So the set of inputs a token's output depends on
grows only along allowed attention edges. The actor tokens ({[CLS], BM}, plus GT in the gt
variant) form a set closed under attention — none of them attends outside it — hence, through
any number of layers, the actor's output depends only on the inputs of that set. Masked logits
are −inf, their softmax weights are exactly 0.0, so the gradient is exactly zero (not merely
small); ``tests/learn/test_policy.py`` checks this with ``torch.equal``. GT tokens never attend
``[CRITIC]`` either, so that in the gt variant the GT tokens the actor reads carry no trace of it.

Belief-map inputs arrive RAW (§8): (μ̂ [m], σ̂ [m], n_c, n_g, n_v). The count channels are
unbounded decayed sums, so the policy feeds ``log1p(count)`` to the patch projection (μ̂ and σ̂
are metres of order 1). With ``PolicyConfig.normalize_obs`` every input is then standardised by
running statistics (:class:`RunningNorm`: per feature for the robot state and the privileged
vector, per channel for the maps), which training updates from its rollouts and which travel with
the weights in ``state_dict`` (checkpoints and policy files), so evaluation and export apply the
statistics the policy was trained with.

The action distribution is a diagonal Gaussian over RAW actions that the environment squashes with
tanh (§6). Its state-independent log-std is bounded to ``PolicyConfig.log_std_bounds``: the
Gaussian's entropy grows without limit in σ while the squashed command saturates, so an unbounded
σ lets the entropy bonus buy bang-bang control (docs/training.md, "The action distribution").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal, get_args

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from leap import constants as C

VariantName = Literal["passive", "sweep", "active", "gt"]
"""A policy variant's name (§11), the type of ``TrainConfig.variant``."""
VARIANTS: Final[tuple[str, ...]] = get_args(VariantName)
"""Policy variants (§11), in report order: ("passive", "sweep", "active", "gt")."""
ACTION_DIM: Final = 4
"""Action (v, ψ̇, pan rate, tilt rate), raw (the environment squashes it, §6)."""
CAMERA_ACTION_DIMS: Final = (2, 3)
"""Action channels that steer the camera; ignored by the passive and sweep environments."""
MAP_SIZE: Final = 32
"""Side of every belief / GT view [cells] (§8)."""
PATCH: Final = 8
"""Patch side and stride of the map tokenisers [cells] (§10)."""
NUM_PATCHES: Final = (MAP_SIZE // PATCH) ** 2
"""Patches per map: 16."""
NORM_CLIP: Final = 5.0
"""Normalised inputs are clipped to ±this many running standard deviations."""

# Token layout (§10): 1 + 1 + 4 · 16 = 66 tokens.
CLS: Final = 0
CRITIC: Final = 1
BM_FINE: Final = slice(2, 2 + NUM_PATCHES)
BM_COARSE: Final = slice(BM_FINE.stop, BM_FINE.stop + NUM_PATCHES)
GT_FINE: Final = slice(BM_COARSE.stop, BM_COARSE.stop + NUM_PATCHES)
GT_COARSE: Final = slice(GT_FINE.stop, GT_FINE.stop + NUM_PATCHES)
NUM_TOKENS: Final = GT_COARSE.stop
assert NUM_TOKENS == 66

OBS_SHAPES: Final = {
    "robot": (C.ROBOT_STATE_DIM,),
    "privileged": (C.PRIVILEGED_DIM,),
    "bm_fine": (len(C.BELIEF_CHANNELS), MAP_SIZE, MAP_SIZE),
    "bm_coarse": (len(C.BELIEF_CHANNELS), MAP_SIZE, MAP_SIZE),
    "gt_fine": (2, MAP_SIZE, MAP_SIZE),
    "gt_coarse": (2, MAP_SIZE, MAP_SIZE),
}
"""Per-environment shape of every observation entry the policy reads (§9)."""


@dataclass(frozen=True, kw_only=True)
class PolicyConfig:
    """Architecture of the actor-critic (§10; width and heads are the spec's suggestion)."""

    width: int = 128
    """Token width d_model."""
    heads: int = 4
    """Attention heads; must divide ``width``."""
    layers: int = 3
    """Pre-norm Transformer encoder layers."""
    mlp_ratio: int = 4
    """Hidden width of each layer's MLP as a multiple of ``width``."""
    init_log_std: float = 0.0
    """Initial value of the state-independent log standard deviation (σ = 1 in raw action units, the
    upper bound: starting at σ = 0.5 explored less and timed out more in the recipe ablation,
    docs/training.md)."""
    log_std_bounds: tuple[float, float] | None = (math.log(0.05), math.log(1.0))
    """(min, max) of the log standard deviation (σ ∈ [0.05, 1]); None: unbounded (checkpoints
    written before the bound existed load with None)."""
    normalize_obs: bool = True
    """Standardise the network inputs by running statistics (:class:`RunningNorm`); checkpoints
    written before normalisation existed load with False."""

    def __setstate__(self, state: dict) -> None:
        # A config pickled before a field existed is restored with that field's legacy value, so an
        # old checkpoint builds the network it was trained as.
        object.__setattr__(self, "__dict__", {**POLICY_LEGACY, **state})

    def __post_init__(self) -> None:
        if self.width <= 0 or self.heads <= 0 or self.layers <= 0 or self.mlp_ratio <= 0:
            raise ValueError(
                f"width, heads, layers, mlp_ratio must be > 0, got {self.width}, {self.heads}, "
                f"{self.layers}, {self.mlp_ratio}"
            )
        if self.width % self.heads:
            raise ValueError(f"heads ({self.heads}) must divide width ({self.width})")
        if not math.isfinite(self.init_log_std):
            raise ValueError(f"init_log_std must be finite, got {self.init_log_std}")
        if self.log_std_bounds is not None:
            lo, hi = (float(v) for v in self.log_std_bounds)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(
                    f"log_std_bounds must be finite (min, max) with min < max, got {self.log_std_bounds}"
                )
            if not lo <= self.init_log_std <= hi:
                raise ValueError(
                    f"init_log_std ({self.init_log_std:.4g}) must lie within log_std_bounds ({lo:.4g}, {hi:.4g})"
                )
            object.__setattr__(self, "log_std_bounds", (lo, hi))


POLICY_LEGACY: Final = {"init_log_std": 0.0, "log_std_bounds": None, "normalize_obs": False}
"""Values of :class:`PolicyConfig` fields for configs pickled before those fields existed."""


def attention_mask(variant: str) -> Tensor:
    """The (66, 66) boolean attention mask of a variant (True = query row may attend key column).

    Args:
        variant: One of :data:`VARIANTS`.

    Returns:
        Mask, shape (66, 66), bool, on the CPU.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    actor_rows = torch.zeros(NUM_TOKENS, dtype=torch.bool)  # [CLS] and the BM tokens
    actor_rows[CLS] = actor_rows[BM_FINE] = actor_rows[BM_COARSE] = True
    gt_cols = torch.zeros(NUM_TOKENS, dtype=torch.bool)
    gt_cols[GT_FINE] = gt_cols[GT_COARSE] = True

    mask = torch.ones(NUM_TOKENS, NUM_TOKENS, dtype=torch.bool)
    mask[:, CRITIC] = False  # nobody but [CRITIC] itself reads [CRITIC] ...
    mask[CRITIC, :] = True  # ... and [CRITIC] attends everything
    if variant != "gt":
        mask[actor_rows[:, None] & gt_cols[None, :]] = False
    return mask


def action_mask(variant: str) -> Tensor:
    """Which action channels the policy controls (True) in a variant, shape (4,), bool.

    Passive and sweep environments ignore the camera channels (2, 3). PPO excludes those channels
    from the log-probability and the entropy, and the policy emits 0 there, so no gradient and no
    entropy bonus is spent on an action with no effect.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    m = torch.ones(ACTION_DIM, dtype=torch.bool)
    if variant in ("passive", "sweep"):
        m[list(CAMERA_ACTION_DIMS)] = False
    return m


def scale_belief(bm: Tensor) -> Tensor:
    """Network input of a raw belief map: counts → log1p(counts); μ̂, σ̂ unchanged.

    Args:
        bm: Raw belief views (μ̂ [m], σ̂ [m], n_c, n_g, n_v), shape (B, 5, 32, 32), float.

    Returns:
        Scaled views, same shape and dtype.
    """
    counts = torch.log1p(bm[:, 2:5].clamp_min(0.0))
    return torch.cat((bm[:, :2], counts), dim=1)


class RunningNorm(nn.Module):
    """Running mean and variance of a feature vector, and standardisation by them.

    Statistics are kept per feature along ``dim`` of the inputs (1 for (B, F) vectors and for
    (B, C, H, W) maps, whose H·W cells all count as samples of their channel) and merged batch by
    batch with the parallel variance formula (Chan et al. 1979); the running values are float64. The
    buffers are part of ``state_dict``. Before the first update the mean is 0 and the variance 1
    (identity).

    Args:
        features: Number of features F (or channels C).
        eps: Added to the variance before the square root (a floor on the divisor).
    """

    def __init__(self, features: int, *, eps: float = 1e-4) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(features, dtype=torch.float64))
        self.register_buffer("var", torch.ones(features, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @staticmethod
    def _moments(x: Tensor) -> tuple[Tensor, Tensor, float]:
        """Per-feature mean and (biased) variance of a batch, and its sample count per feature."""
        dims = [d for d in range(x.dim()) if d != 1]
        var, mean = torch.var_mean(x.float(), dim=dims, correction=0)
        return mean.double(), var.double(), x.numel() / x.shape[1]

    @torch.no_grad()
    def update(self, x: Tensor, reduce=None) -> None:
        """Merge the statistics of a batch ``x`` (B, F) or (B, C, H, W) into the running ones.

        Args:
            x: Batch of raw (already ``log1p``-scaled, for belief maps) inputs.
            reduce: Optional callable averaging a float64 tensor over processes (torchrun): the
                batch moments are averaged before merging, so every rank keeps the same statistics.
        """
        mean, var, n = self._moments(x)
        if reduce is not None:
            second = reduce(torch.stack((mean, var + mean.square())))
            mean, var = second[0], (second[1] - second[0].square()).clamp_min(0.0)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta.square() * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: Tensor) -> Tensor:
        """``clip((x − mean)/sqrt(var + eps), ±NORM_CLIP)`` in ``x``'s dtype."""
        shape = (1, -1) + (1,) * (x.dim() - 2)
        mean = self.mean.to(x.dtype).reshape(shape)
        inv = torch.rsqrt(self.var + self.eps).to(x.dtype).reshape(shape)
        return ((x - mean) * inv).clamp(-NORM_CLIP, NORM_CLIP)


_NORMALIZED: Final = ("robot", "privileged", "bm_fine", "bm_coarse", "gt_fine", "gt_coarse")
"""Observation entries standardised by :class:`RunningNorm` when ``normalize_obs`` is on."""


class _EncoderLayer(nn.Module):
    """Pre-norm Transformer layer: x += MHA(LN(x), mask); x += MLP(LN(x))."""

    def __init__(self, width: int, heads: int, mlp_ratio: int) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width)
        )

    def forward(self, x: Tensor, mask: Tensor | None) -> Tensor:
        b, t, d = x.shape
        qkv = self.qkv(self.norm1(x)).view(b, t, 3, self.heads, d // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, heads, T, d_head)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        x = x + self.proj(a.transpose(1, 2).reshape(b, t, d))
        return x + self.mlp(self.norm2(x))


class ActorCritic(nn.Module):
    """Masked Transformer actor-critic (§10): Gaussian actor on [CLS], value on [CRITIC].

    Args:
        variant: One of :data:`VARIANTS`; fixes the attention and action masks.
        config: Architecture; defaults to :class:`PolicyConfig` ().
    """

    def __init__(self, *, variant: str, config: PolicyConfig | None = None) -> None:
        super().__init__()
        cfg = config or PolicyConfig()
        self.variant = variant
        self.config = cfg
        w = cfg.width
        n_bm = len(C.BELIEF_CHANNELS)
        self.embed_robot = nn.Linear(C.ROBOT_STATE_DIM, w)
        self.embed_privileged = nn.Linear(C.PRIVILEGED_DIM, w)
        self.embed_bm_fine = nn.Conv2d(n_bm, w, kernel_size=PATCH, stride=PATCH)
        self.embed_bm_coarse = nn.Conv2d(n_bm, w, kernel_size=PATCH, stride=PATCH)
        self.embed_gt_fine = nn.Conv2d(2, w, kernel_size=PATCH, stride=PATCH)
        self.embed_gt_coarse = nn.Conv2d(2, w, kernel_size=PATCH, stride=PATCH)
        self.pos_embed = nn.Parameter(torch.randn(4 * NUM_PATCHES, w) * 0.02)
        self.layers = nn.ModuleList(_EncoderLayer(w, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(w)
        self.actor_head = nn.Linear(w, ACTION_DIM)
        self.critic_head = nn.Linear(w, 1)
        self.log_std = nn.Parameter(torch.full((ACTION_DIM,), cfg.init_log_std))
        self.obs_norm = (
            nn.ModuleDict({k: RunningNorm(OBS_SHAPES[k][0]) for k in _NORMALIZED})
            if cfg.normalize_obs
            else None
        )
        self.register_buffer("attn_mask", attention_mask(variant), persistent=False)
        self.register_buffer("action_mask", action_mask(variant), persistent=False)
        # Small actor output at init: actions start near 0 (mid-range after squashing).
        nn.init.normal_(self.actor_head.weight, std=0.01)
        nn.init.zeros_(self.actor_head.bias)

    # -- encoder --------------------------------------------------------------------------------
    @staticmethod
    def _patches(conv: nn.Conv2d, x: Tensor) -> Tensor:
        """Non-overlapping 8 × 8 patch embedding, (B, C, 32, 32) → (B, 16, width), patches row-major.

        Computes ``conv(x).flatten(2).transpose(1, 2)`` (kernel = stride = 8) as one GEMM over the
        unfolded patches (a reshape, no copy loop): one tensor-core matmul on GPUs, friendly to
        ``torch.compile`` and bf16 autocast.
        """
        b, c, h, w = x.shape
        p = PATCH
        patches = x.reshape(b, c, h // p, p, w // p, p).permute(0, 2, 4, 1, 3, 5).reshape(b, -1, c * p * p)
        return F.linear(patches, conv.weight.reshape(conv.out_channels, -1), conv.bias)

    # -- inputs -----------------------------------------------------------------------------------
    @staticmethod
    def scaled(obs: dict[str, Tensor]) -> dict[str, Tensor]:
        """The entries of ``obs`` the network reads, belief maps ``log1p``-scaled (:func:`scale_belief`)."""
        return {
            k: scale_belief(v) if k in ("bm_fine", "bm_coarse") else v
            for k, v in obs.items()
            if k in OBS_SHAPES
        }

    def inputs(self, obs: dict[str, Tensor]) -> dict[str, Tensor]:
        """The network inputs of ``obs``: :meth:`scaled`, then standardised when ``normalize_obs``."""
        x = self.scaled(obs)
        if self.obs_norm is not None:
            x = {k: self.obs_norm[k](v) for k, v in x.items()}
        return x

    @torch.no_grad()
    def update_normalization(self, obs: dict[str, Tensor], reduce=None) -> None:
        """Merge a batch of observations into the running input statistics (no-op without
        ``normalize_obs``). Training calls it once per rollout step, before the forward pass.

        Args:
            obs: Observation dict (entries of :data:`OBS_SHAPES`; others are ignored).
            reduce: See :meth:`RunningNorm.update` (averaging over torchrun processes).
        """
        if self.obs_norm is None:
            return
        for k, v in self.scaled(obs).items():
            self.obs_norm[k].update(v.float(), reduce)

    def tokens(self, obs: dict[str, Tensor]) -> Tensor:
        """Embed an observation into the (B, 66, width) token sequence (layout: module docstring)."""
        x = self.inputs(obs)
        patches = (
            torch.cat(
                (
                    self._patches(self.embed_bm_fine, x["bm_fine"]),
                    self._patches(self.embed_bm_coarse, x["bm_coarse"]),
                    self._patches(self.embed_gt_fine, x["gt_fine"]),
                    self._patches(self.embed_gt_coarse, x["gt_coarse"]),
                ),
                dim=1,
            )
            + self.pos_embed
        )
        cls = self.embed_robot(x["robot"])[:, None]
        critic = self.embed_privileged(x["privileged"])[:, None]
        return torch.cat((cls, critic, patches), dim=1)

    def forward(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Actor mean and critic value of a batch of observations.

        Args:
            obs: Observation dict with the entries of :data:`OBS_SHAPES`, each (B, *shape), float.

        Returns:
            ``(mean, value)``: Gaussian mean over raw actions, shape (B, 4) (0 on channels the
            variant does not control), and value, shape (B,); both float32.
        """
        x = self.tokens(obs)
        mask = self.attn_mask
        for layer in self.layers:
            x = layer(x, mask)
        x = self.norm(x)
        mean = self.actor_head(x[:, CLS]).float() * self.action_mask
        value = self.critic_head(x[:, CRITIC]).float().squeeze(-1)
        return mean, value

    # -- distribution ---------------------------------------------------------------------------
    def effective_log_std(self) -> Tensor:
        """The log standard deviation in use, shape (4,), float32: ``log_std`` clamped to
        ``log_std_bounds`` (unchanged when the config has none)."""
        log_std = self.log_std.float()
        bounds = self.config.log_std_bounds
        return log_std if bounds is None else log_std.clamp(bounds[0], bounds[1])

    @torch.no_grad()
    def project_log_std_(self) -> None:
        """Clamp the ``log_std`` parameter into ``log_std_bounds`` in place (after an optimiser step),
        so the parameter never drifts past the bound where its gradient is cut."""
        bounds = self.config.log_std_bounds
        if bounds is not None:
            self.log_std.clamp_(bounds[0], bounds[1])

    def std(self) -> Tensor:
        """Standard deviation of the Gaussian, shape (4,), float32 (state-independent)."""
        return self.effective_log_std().exp()

    def log_prob_entropy(self, mean: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        """Log-probability of ``actions`` and entropy, both summed over controlled channels only.

        Args:
            mean: Gaussian mean, shape (B, 4).
            actions: Raw actions, shape (B, 4).

        Returns:
            ``(log_prob, entropy)``, each shape (B,), float32.
        """
        log_std = self.effective_log_std()
        m = self.action_mask.to(mean.dtype)
        z = (actions - mean) * torch.exp(-log_std)
        lp = -0.5 * z.square() - log_std - 0.5 * math.log(2.0 * math.pi)
        ent = (0.5 + 0.5 * math.log(2.0 * math.pi) + log_std).expand_as(mean)
        return (lp * m).sum(-1), (ent * m).sum(-1)

    def sample(self, mean: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Draw raw actions ~ N(mean, std²), 0 on uncontrolled channels; shape (B, 4), float32."""
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return (mean + noise * self.std()) * self.action_mask

    def act_deterministic(self, obs: dict[str, Tensor]) -> Tensor:
        """The actor's mean action using only the tokens it may see (deployment, §10 footnote).

        Builds only the actor token set — [CLS] and BM (and GT in the gt variant) — so the
        privileged vector (and, except for gt, the GT maps) need not be present in ``obs``. Equal
        to ``forward(obs)[0]`` up to floating-point summation order.

        Returns:
            Mean action, shape (B, 4), float32.
        """
        keys = ("robot", "bm_fine", "bm_coarse") + (("gt_fine", "gt_coarse") if self.variant == "gt" else ())
        x = self.inputs({k: obs[k] for k in keys})
        cls = self.embed_robot(x["robot"])[:, None]
        parts = [
            self._patches(self.embed_bm_fine, x["bm_fine"]),
            self._patches(self.embed_bm_coarse, x["bm_coarse"]),
        ]
        if self.variant == "gt":
            parts += [
                self._patches(self.embed_gt_fine, x["gt_fine"]),
                self._patches(self.embed_gt_coarse, x["gt_coarse"]),
            ]
        patches = torch.cat(parts, dim=1) + self.pos_embed[: len(parts) * NUM_PATCHES]
        x = torch.cat((cls, patches), dim=1)  # all actor tokens attend each other freely
        for layer in self.layers:
            x = layer(x, None)
        return self.actor_head(self.norm(x[:, 0])).float() * self.action_mask


def validate_obs(obs: dict[str, Tensor], *, name: str = "obs") -> int:
    """Check an observation dict against :data:`OBS_SHAPES`; return the batch size B.

    Raises:
        ValueError: naming the missing entry or the offending shape.
    """
    batch = None
    for key, shape in OBS_SHAPES.items():
        if key not in obs:
            raise ValueError(f"{name} lacks entry {key!r}; expected keys {sorted(OBS_SHAPES)}")
        x = obs[key]
        if x.ndim != 1 + len(shape) or tuple(x.shape[1:]) != shape:
            raise ValueError(
                f"{name}[{key!r}] must have shape (B, {', '.join(map(str, shape))}), got {tuple(x.shape)}"
            )
        if batch is None:
            batch = x.shape[0]
        elif x.shape[0] != batch:
            raise ValueError(f"{name}[{key!r}] has batch {x.shape[0]}, other entries have {batch}")
    assert batch is not None
    return batch
