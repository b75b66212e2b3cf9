"""Training configuration and presets (SPEC §10, paper Table III; docs/training.md).

One frozen dataclass, :class:`TrainConfig`, with a docstring line per field; presets are factory
functions (:func:`paper`, :func:`cpu`, :func:`fast`) looked up by name in :data:`PRESETS`
(:func:`preset`), and variations are made with ``dataclasses.replace`` or on the ``leap-train``
command line (tyro).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.env.config import EnvConfig
from leap.learn.policy import VARIANTS, PolicyConfig, VariantName
from leap.learn.ppo import PPOConfig

_PPO = PPOConfig()  # paper Table III values, written once in ppo.py

PAPER_STEPS = 900_000_000
"""Paper training budget [env steps] for passive / sweep / active (§10)."""
PAPER_STEPS_GT = 400_000_000
"""Paper training budget [env steps] for the gt oracle (§10)."""
CURRICULUM_START = 0.1
"""Both presets' initial difficulty d_i (§5): spawns a tenth of the chain from the goal."""


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything ``leap-train`` needs (defaults: the paper's setting on one GPU)."""

    variant: VariantName = "active"
    """Policy/camera variant (§11); overrides ``env.variant``."""
    backend: str | None = None
    """leap compute backend for raycast, belief and φ ('numpy', 'taichi', 'warp'); None: $LEAP_BACKEND or numpy."""
    device: str = "cuda"
    """Torch device of the policy and the environment tensors ('cpu', 'cuda'; 'cuda' → cuda:LOCAL_RANK under torchrun)."""
    num_envs: int = 4096
    """Environments per process (each torchrun rank steps its own); overrides ``env.num_envs``."""
    total_steps: int = PAPER_STEPS
    """Training budget in environment steps summed over all processes, a warm start's steps included
    (``init_from`` without ``restart_schedules``); iterations = total_steps // (rollout · num_envs · world size)."""
    schedule_steps: int | None = None
    """Budget [env steps] the linear lr and entropy schedules run over; None: ``total_steps`` (they
    reach their final values at the run's last iteration). A longer value reproduces a run whose
    schedules were laid over a budget it never trained (e.g. 900 M while training 20 M)."""
    restart_schedules: bool = False
    """With ``init_from``: start the schedules (and the step budget) at 0 instead of continuing from
    the steps the loaded weights were trained for."""
    seed: int = 0
    """Seed of the policy init, action sampling and minibatch order; rank r's environments use seed + 1000·r."""
    rollout: int = 64
    """Steps per environment per iteration (rollout length T)."""
    epochs: int = _PPO.epochs
    """PPO passes over each rollout."""
    minibatches: int = _PPO.minibatches
    """Minibatches per pass (per process)."""
    gamma: float = _PPO.gamma
    """Discount γ."""
    lam: float = _PPO.lam
    """GAE λ."""
    lr: float = _PPO.lr
    """Adam learning rate at the first iteration (linear to ``lr_final``)."""
    lr_final: float = _PPO.lr_final
    """Learning rate at the last iteration."""
    value_coef: float = _PPO.value_coef
    """Value-loss coefficient c_v."""
    clip: float = _PPO.clip
    """PPO clip ε (surrogate and value)."""
    max_grad_norm: float = _PPO.max_grad_norm
    """Gradient-norm clip."""
    entropy_coef: float = _PPO.entropy_coef
    """Entropy coefficient at the first iteration (linear to ``entropy_coef_final``)."""
    entropy_coef_final: float = _PPO.entropy_coef_final
    """Entropy coefficient at the last iteration."""
    lr_schedule: Literal["linear", "adaptive"] = "linear"
    """'linear': ``lr`` → ``lr_final`` over the schedule (the paper's); 'adaptive': rsl_rl's KL-adaptive rate."""
    desired_kl: float = 0.01
    """Target approx-KL per minibatch of ``lr_schedule='adaptive'``."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Transformer architecture (§10)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """Environment configuration (preset-derived); its num_envs and variant are replaced by the fields above."""
    families: tuple[str, ...] = C.FAMILIES
    """Terrain families of the tile pool (§2)."""
    tile_seeds: tuple[int, ...] = tuple(C.TRAIN_SEEDS)
    """Training seeds per family (§2); the pool has len(families) · len(tile_seeds) tiles."""
    tile_resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution the tiles are generated and solved at [m/cell] (cached on disk)."""
    bf16: bool = False
    """Run the policy forward passes under bfloat16 autocast (CUDA; CPU works but is slow)."""
    compile: bool = False
    """Wrap the policy forward in torch.compile."""
    cuda_graphs: bool = False
    """Run each PPO minibatch step (gather, forward, backward, clip, check, Adam) and the core of each
    environment step (everything before the in-place resets; ``NavEnv(cuda_graphs=True)``) as
    replays of CUDA graphs (one process on CUDA, the warp backend; docs/training.md, "CUDA graphs"),
    and the validation environment's step likewise. Both graphed steps match the eager ones on an
    NVIDIA H200 (their CUDA tests, 2026-12-20); off by default until the speed-up is measured."""
    checkpoint_every: int = 50
    """Write ``<log_dir>/checkpoint.pt`` every this many iterations (and at the end)."""
    exact_resume: bool = True
    """Store every environment's episode state (belief grids, observations) in the checkpoint, so a
    resume continues bit-exactly. At the paper preset's 4096 envs that is ≈ 0.6 GB per checkpoint, so
    the paper preset turns it off: then a checkpoint holds the policy, optimiser, schedule position,
    RNGs and each env's curriculum difficulty (≈ 9 MB), and a resume starts fresh episodes at the
    saved difficulties (rsl_rl's practice)."""
    compact_copy: bool = False
    """With ``exact_resume``: also write ``<log_dir>/checkpoint.compact.pt`` at every checkpoint, the
    compact form (≈ 9 MB at the paper size). For time-sliced GPU work: resume exactly from the large
    checkpoint while the machine lasts, carry the compact one to the next machine."""
    log_dir: str = "runs/leap"
    """Directory of the TensorBoard events (or metrics.jsonl fallback) and checkpoints."""
    resume: str | None = None
    """Checkpoint to continue from exactly (model, optimiser, schedule position, curriculum, RNG)."""
    init_from: str | None = None
    """Policy file (``leap-eval`` format) or training checkpoint whose policy weights start this run
    (fine-tuning, warm start); the optimiser, schedules, curriculum and RNGs start fresh. Needs the
    same variant and policy architecture; excludes ``resume``."""
    stop_after: int | None = None
    """Stop (with a checkpoint) after this many iterations of THIS invocation; for time-sliced jobs and tests."""
    time_budget_s: float | None = None
    """Stop (with a checkpoint) before an iteration that would end more than this many seconds
    after THIS invocation started (setup included): the next iteration is expected to take what the
    last one did, plus the last validation's time when it validates and the last checkpoint's; the
    first iteration always runs. For GPU time that comes in 10-minute slices."""
    progress: bool = True
    """Show a tqdm progress bar on rank 0."""
    threads: int = 0
    """torch intra-op CPU threads per process (torch.set_num_threads); 0 keeps torch's default."""
    validate_every: int = 25
    """Run the fixed-difficulty validation (:mod:`leap.learn.validation`) every this many iterations
    (and after the last); 0 turns it off."""
    validation_difficulties: tuple[float, ...] = (0.3, 0.6, 1.0)
    """Spawn distances d of the validation episodes."""
    validation_episodes: int = 256
    """Validation episodes per spawn distance (and per action mode)."""
    validation_layouts: int = 4
    """Validation layouts per family: tile seeds VALIDATION_SEED_OFFSET + k, disjoint from the
    training seeds and from the held-out layouts of ``leap-eval``."""
    validation_sampled: bool = True
    """Also validate the sampled policy (the behaviour PPO trains) beside the mean action."""

    def __setstate__(self, state: dict) -> None:
        # Configs pickled before a field existed get its legacy value (no validation ran then).
        object.__setattr__(self, "__dict__", {**TRAIN_LEGACY, **state})

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in ("num_envs", "total_steps", "rollout", "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if self.init_from is not None and self.resume is not None:
            raise ValueError(
                "init_from and resume exclude each other: resume continues a run, init_from starts "
                f"a new one from trained weights (got init_from={self.init_from!r}, resume={self.resume!r})"
            )
        if self.compact_copy and not self.exact_resume:
            raise ValueError("compact_copy needs exact_resume: without it the checkpoint is compact already")
        if self.threads < 0:
            raise ValueError(f"threads must be ≥ 0, got {self.threads}")
        if self.stop_after is not None and self.stop_after < 1:
            raise ValueError(f"stop_after must be ≥ 1 or None, got {self.stop_after}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ValueError(f"time_budget_s must be > 0 seconds or None, got {self.time_budget_s}")
        if self.minibatches > self.rollout * self.num_envs:
            raise ValueError(
                f"minibatches ({self.minibatches}) must not exceed rollout · num_envs "
                f"({self.rollout} · {self.num_envs})"
            )
        if not self.families or any(f not in C.FAMILIES for f in self.families):
            raise ValueError(f"families must be a non-empty subset of {C.FAMILIES}, got {self.families}")
        if self.env.tile_sampling == "family" and self.num_envs < len(set(self.families)):
            raise ValueError(
                f"num_envs ({self.num_envs}) must be ≥ the {len(set(self.families))} families with "
                "env.tile_sampling='family' (each environment keeps one family); pass more "
                "environments, fewer --families or --env.tile-sampling pool"
            )
        if not self.tile_seeds:
            raise ValueError("tile_seeds must not be empty")
        if not (self.tile_resolution > 0 and math.isfinite(self.tile_resolution)):
            raise ValueError(f"tile_resolution must be > 0 m, got {self.tile_resolution}")
        if self.schedule_steps is not None and self.schedule_steps < self.total_steps:
            raise ValueError(
                f"schedule_steps ({self.schedule_steps}) must be None or ≥ total_steps ({self.total_steps})"
            )
        if self.restart_schedules and self.init_from is None:
            raise ValueError("restart_schedules only applies to init_from (a resume always continues)")
        if self.validate_every < 0 or self.validation_episodes < 1 or self.validation_layouts < 1:
            raise ValueError(
                "validate_every must be ≥ 0, validation_episodes and validation_layouts ≥ 1; got "
                f"{self.validate_every}, {self.validation_episodes}, {self.validation_layouts}"
            )
        if not self.validation_difficulties or any(
            not 0.0 <= float(d) <= 1.0 for d in self.validation_difficulties
        ):
            raise ValueError(
                f"validation_difficulties must be a non-empty tuple of d in [0, 1], got {self.validation_difficulties}"
            )
        self.ppo()  # validates the PPO fields with PPOConfig's messages

    def ppo(self) -> PPOConfig:
        """The PPO hyper-parameters of this config."""
        return PPOConfig(
            epochs=self.epochs,
            minibatches=self.minibatches,
            gamma=self.gamma,
            lam=self.lam,
            lr=self.lr,
            lr_final=self.lr_final,
            value_coef=self.value_coef,
            clip=self.clip,
            max_grad_norm=self.max_grad_norm,
            entropy_coef=self.entropy_coef,
            entropy_coef_final=self.entropy_coef_final,
            lr_schedule=self.lr_schedule,
            desired_kl=self.desired_kl,
        )

    def env_config(self) -> EnvConfig:
        """``env`` with this config's ``num_envs`` and ``variant``."""
        return replace(self.env, num_envs=self.num_envs, variant=self.variant)

    def steps_per_iteration(self, world_size: int = 1) -> int:
        """Environment steps of one iteration over ``world_size`` processes."""
        return self.rollout * self.num_envs * world_size

    def num_iterations(self, world_size: int = 1) -> int:
        """Training iterations of the whole budget for ``world_size`` processes (at least 1)."""
        return max(1, self.total_steps // self.steps_per_iteration(world_size))

    def schedule_iterations(self, world_size: int = 1) -> int:
        """Iterations the linear schedules run over (``schedule_steps``, else :meth:`num_iterations`)."""
        if self.schedule_steps is None:
            return self.num_iterations(world_size)
        return max(1, self.schedule_steps // self.steps_per_iteration(world_size))


def paper(variant: VariantName = "active", **overrides) -> TrainConfig:
    """The paper's run (§10, Table III): 4096 envs per GPU, rollout 64, 900 M steps (400 M for gt),
    the 200 × 116 D435 image, all 5 families × 100 training seeds at r = 0.025 m, bf16 on CUDA,
    curriculum from d = 0.1, each environment kept in one terrain family."""
    cfg = TrainConfig(
        variant=variant,
        device="cuda",
        num_envs=4096,
        total_steps=PAPER_STEPS_GT if variant == "gt" else PAPER_STEPS,
        # §5 leaves d_i's start open. A reverse curriculum starts near the goal and moves out as the
        # policy succeeds ("scales the difficulty as the policy improves"): from d = 1 the first
        # millions of steps end almost only in falls and never see the goal (docs/training.md).
        # The paper does not say how an episode picks its tile. Each environment keeps one family
        # (d_i then follows that family's competence): the 2026-12-20 ablation, docs/training.md.
        env=EnvConfig(variant=variant, initial_difficulty=CURRICULUM_START, tile_sampling="family"),
        bf16=True,
        exact_resume=False,
        validation_episodes=128,
    )
    return replace(cfg, **overrides)


def cpu(variant: VariantName = "active", **overrides) -> TrainConfig:
    """A run meant to show learning on a 2-core CPU within about an hour on an easy curriculum.

    32 environments with a 40 × 24 px image (the D435 field of view over fewer pixels), two
    families × 4 seeds solved at r = 0.1 m, initial difficulty 0.1 (spawns ≈ 2.5 m of φ from the
    goal), the Taichi backend for raycast and belief (≈ 3× faster than numpy on the CPU), a narrow
    Transformer (width 32, 4 heads, 3 layers, MLP ×2: the PPO update dominates a CPU iteration and
    costs ∝ width), rollout 32, 8 minibatches of 128 samples, 400 k steps (390 iterations of 1024
    steps), one torch thread (``--threads 2`` on an idle 2-core box). Measurements and the reasons:
    docs/training.md.
    """
    cfg = TrainConfig(
        variant=variant,
        device="cpu",
        backend="taichi",
        num_envs=32,
        total_steps=400_000,
        rollout=32,
        minibatches=8,
        policy=PolicyConfig(width=32, heads=4, layers=3, mlp_ratio=2),
        env=EnvConfig(
            num_envs=32,
            variant=variant,
            camera=Intrinsics(width=40, height=24),
            initial_difficulty=CURRICULUM_START,
            tile_sampling="family",
        ),
        families=("islands", "pillars"),
        tile_seeds=(0, 1, 2, 3),
        tile_resolution=0.1,
        checkpoint_every=10,
        log_dir="runs/leap-cpu",
        threads=1,
        # ≈ 1 min per validation of 48 episodes on a 2-core CPU: every 100 iterations (≈ 10 min) keeps
        # it near a tenth of the run (docs/training.md).
        validate_every=100,
        validation_difficulties=(0.1, 0.2, 0.3),
        validation_episodes=8,
        validation_layouts=2,
    )
    return replace(cfg, **overrides)


def fast(variant: VariantName = "active", **overrides) -> TrainConfig:
    """The paper preset with the three options that change a value the paper states (docs/training.md,
    "The recipe"): γ 0.995 instead of 0.99, the training-only 15 s stall truncation, and the
    KL-adaptive learning rate (target 0.01) instead of lr 5e-4 → 0. The ablation's ``fast`` arm."""
    cfg = paper(variant)
    cfg = replace(
        cfg,
        gamma=0.995,
        lr_schedule="adaptive",
        env=replace(cfg.env, stall_timeout_s=15.0),
        log_dir="runs/leap-fast",
    )
    return replace(cfg, **overrides)


TRAIN_LEGACY = {
    "schedule_steps": None,
    "restart_schedules": False,
    "lr_schedule": "linear",
    "desired_kl": 0.01,
    "validate_every": 0,
    "validation_difficulties": (0.3, 0.6, 1.0),
    "validation_episodes": 256,
    "validation_layouts": 4,
    "validation_sampled": True,
}
"""Values of :class:`TrainConfig` fields for configs pickled before those fields existed."""

PRESETS = {"paper": paper, "fast": fast, "cpu": cpu}
"""Preset factories by name (``leap-train --preset NAME``)."""


def preset(name: str, variant: VariantName = "active", **overrides) -> TrainConfig:
    """The config of the preset ``name`` (a key of :data:`PRESETS`) for ``variant``; ``ValueError``
    listing the presets for an unknown name."""
    try:
        factory = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None
    return factory(variant, **overrides)
