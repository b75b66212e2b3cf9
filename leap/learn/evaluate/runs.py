"""The evaluated agents (SPEC §12): :class:`Run`, the controllers that drive an environment, the
scripted planner's runs and the loading of ``leap-train`` checkpoints and shipped policies.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.env import NavEnv
from leap.learn.env.config import EnvConfig, Variant, cpu_test_config
from leap.learn.planner import PLANNER_PREFIX, ChainPlanner, PlannerConfig

PLANNER_RESOLUTION = 0.1
"""Default tile resolution [m] of planner runs (coarse: quick CPU runs; a checkpoint uses its own)."""
PLANNER_CAMERA = (40, 24)
"""Default image (width, height) [px] of planner runs (``cpu_test_config``'s D435-FOV image)."""


# -- controllers ----------------------------------------------------------------------------------
class Controller(Protocol):
    """What drives an evaluation environment: a trained policy or the scripted planner.

    A controller may also define ``seed_batch(seed: int)``: :func:`~leap.learn.evaluate.run_episodes`
    calls it (where present) with the batch's environment seed before the batch's first reset, so a
    stochastic controller draws its own noise reproducibly per batch (:class:`PolicyController`).
    """

    def reset(self, env: NavEnv, mask: torch.Tensor) -> None:
        """The environments in ``mask`` (N,) bool start new episodes."""

    def act(self, env: NavEnv, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw actions, shape (N, 4), float32, on ``env.device``."""


ACTIONS = ("mean", "sample")
"""How a policy acts in an evaluation: the Gaussian's mean (deployment, §10) or a sample of it (as in
PPO's rollouts)."""

SAMPLED_SUFFIX = "+sampled"
"""Row-name suffix of a checkpoint evaluated with sampled actions (``active+sampled``)."""

_NOISE_KEY = 0x5A3D
"""Extra SeedSequence entry of the action noise: its stream is independent of the environment's."""


class PolicyController:
    """Actor of a trained ``ActorCritic``: the Gaussian mean (§10 deployment) or a sample of it.

    ``action="mean"`` returns ``policy.act_deterministic(obs)`` (the default, and the only behaviour
    before sampled evaluation existed). ``action="sample"`` returns ``policy.sample(mean, g)``: mean +
    std · N(0, 1), masked by ``policy.action_mask`` — the actions PPO trained with — drawn from a
    private ``torch.Generator`` on the mean's device seeded from ``SeedSequence([seed, batch seed,
    key])``; the batch seed is the environment seed :func:`run_episodes` passes to :meth:`seed_batch`
    (itself derived from the eval seed, the run seed and the batch), so evaluations are reproducible
    and neither the global RNG nor the environment's streams are touched.

    Args:
        policy: The trained actor-critic (evaluation mode is set here).
        action: 'mean' or 'sample' (:data:`ACTIONS`).
        seed: Base seed of the action noise (a checkpoint's run seed); unused by 'mean'.

    Raises:
        ValueError: ``action`` is not one of :data:`ACTIONS`.
    """

    def __init__(self, policy: torch.nn.Module, *, action: str = "mean", seed: int = 0) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {', '.join(map(repr, ACTIONS))}; got {action!r}")
        self.policy = policy.eval()
        self.action = action
        self.seed = int(seed)
        self._batch_seed: int | None = None
        self._generator: torch.Generator | None = None

    def seed_batch(self, seed: int) -> None:
        """Seed the action noise of the batch whose environment seed is ``seed`` (sampled mode)."""
        self._batch_seed = int(seed)
        self._generator = None

    def reset(self, env: NavEnv, mask: torch.Tensor) -> None:
        """Stateless policy: nothing to forget (the noise stream runs on across episodes)."""

    def _noise(self, device: torch.device) -> torch.Generator:
        if self._generator is None or self._generator.device != device:
            entropy = [self.seed % 2**32, _NOISE_KEY]
            if self._batch_seed is not None:
                entropy.insert(1, self._batch_seed % 2**32)
            state = int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] % 2**63)
            self._generator = torch.Generator(device=device).manual_seed(state)
        return self._generator

    @torch.no_grad()
    def act(self, env: NavEnv, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        mean = self.policy.act_deterministic(obs).float()
        if self.action == "mean":
            return mean
        return self.policy.sample(mean, self._noise(mean.device)).float()


@dataclass(frozen=True, kw_only=True)
class Run:
    """One evaluated agent: a checkpoint (one training seed) or one seed of the planner."""

    name: str
    """Table row: the variant ('passive', …, 'gt') of a checkpoint, ``planner-<gaze>`` of the planner."""
    seed: int
    """Training seed (checkpoint) or planner seed; episode randomization derives from it."""
    env: EnvConfig
    """Environment configuration (its num_envs, difficulty and curriculum step are replaced)."""
    resolution: float
    """Tile resolution [m] the layouts are solved at."""
    make_controller: Callable[[], Controller] = field(repr=False, compare=False)
    """Builds a fresh controller (called once per batch of environments)."""
    source: str = ""
    """Checkpoint path, or 'planner'."""
    training_seeds: tuple[int, ...] = tuple(C.TRAIN_SEEDS)
    """Tile seeds the agent was trained on (checked disjoint from the held-out layouts)."""
    backend: str | None = None
    """Backend the agent was trained with (used unless the evaluation names one)."""
    policy: torch.nn.Module | None = field(default=None, repr=False, compare=False)
    """The trained actor-critic of a checkpoint run (None: the planner); :func:`with_action` reads it."""
    action: str = "mean"
    """How a checkpoint run acts: 'mean' or 'sample' (:data:`ACTIONS`); planner runs keep 'mean'."""

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {', '.join(map(repr, ACTIONS))}; got {self.action!r}")

    @property
    def variant(self) -> Variant:
        return self.env.variant


def with_action(run: Run, action: str) -> Run:
    """``run`` acting with ``action`` ('mean' or 'sample', :data:`ACTIONS`).

    A checkpoint run (``run.policy`` set) with 'sample' becomes the row ``<name>+sampled``
    (:data:`SAMPLED_SUFFIX`) with the same seed — so its episodes get the same environment seeds, and
    hence the same spawns, as the mean row's — and a :class:`PolicyController` drawing actions seeded
    from that seed. 'mean' returns a checkpoint run unchanged; planner runs (no policy) are returned
    unchanged in both modes.

    Raises:
        ValueError: ``action`` is not one of :data:`ACTIONS`, or 'mean' is asked of a sampling run.
    """
    if action not in ACTIONS:
        raise ValueError(f"action must be one of {', '.join(map(repr, ACTIONS))}; got {action!r}")
    if run.policy is None or action == run.action:
        return run
    if run.action != "mean":
        raise ValueError(f"run {run.name!r} already acts with {run.action!r}")
    policy, seed = run.policy, run.seed
    return replace(
        run,
        name=f"{run.name}{SAMPLED_SUFFIX}",
        action=action,
        make_controller=lambda: PolicyController(policy, action=action, seed=seed),
    )


def planner_runs(
    gazes: Sequence[str],
    seeds: Sequence[int],
    *,
    resolution: float = PLANNER_RESOLUTION,
    camera: tuple[int, int] = PLANNER_CAMERA,
    planner: PlannerConfig | None = None,
) -> list[Run]:
    """Runs of the scripted chain planner (a privileged baseline, rows ``planner-<gaze>``).

    Args:
        gazes: Gaze modes among 'passive', 'sweep', 'active'.
        seeds: Planner seeds (one run per gaze and seed; they randomize the episodes).
        resolution: Tile resolution [m].
        camera: Image (width, height) [px] with the D435 field of view.
        planner: Planner gains (its ``gaze`` is replaced per run).
    """
    base = planner or PlannerConfig()
    runs = []
    for gaze in gazes:
        pcfg = replace(base, gaze=gaze)
        env = cpu_test_config(
            variant=pcfg.gaze, camera=Intrinsics(width=int(camera[0]), height=int(camera[1]))
        )
        for s in seeds:
            runs.append(
                Run(
                    name=f"{PLANNER_PREFIX}{pcfg.gaze.value}",
                    seed=int(s),
                    env=env,
                    resolution=resolution,
                    make_controller=lambda pcfg=pcfg: ChainPlanner(pcfg),
                    source="planner",
                )
            )
    return runs


# -- checkpoints and shipped policies ----------------------------------------------------------
def _train_config_from_repr(text: str):
    """Rebuild the ``TrainConfig`` a checkpoint stores as ``repr(cfg)``.

    Enum members print as ``<Variant.ACTIVE: 'active'>``; they are replaced by their value (the
    configs accept the plain string). Evaluated with only the config classes in scope; the
    checkpoint itself is a pickle of our own training output (``load_checkpoint``).
    """
    from leap.learn.config import TrainConfig
    from leap.learn.policy import PolicyConfig

    text = re.sub(r"<\w+\.\w+: ('[^']*')>", r"\1", text)
    from leap.learn.config import TRAIN_LEGACY
    from leap.learn.env.config import ENV_LEGACY
    from leap.learn.policy import POLICY_LEGACY

    def legacy(cls, defaults):
        # A repr written before a field existed lacks it: the field takes its legacy value.
        return lambda **kw: cls(**{**defaults, **kw})

    scope = {
        "TrainConfig": legacy(TrainConfig, TRAIN_LEGACY),
        "PolicyConfig": legacy(PolicyConfig, POLICY_LEGACY),
        "EnvConfig": legacy(EnvConfig, ENV_LEGACY),
        "Intrinsics": Intrinsics,
        "inf": math.inf,
        "nan": math.nan,
    }
    cfg = eval(text, {"__builtins__": {}}, scope)
    if not isinstance(cfg, TrainConfig):
        raise ValueError("the checkpoint's 'config' is not a TrainConfig repr")
    return cfg


SHIPPED_PREFIX = "shipped:"
"""``--checkpoint shipped:<variant>`` names a policy file shipped in the package (``leap/data/policies``);
``shipped:<set>/<variant>`` one of another shipped set (:data:`SHIPPED_SETS`)."""

SHIPPED_SETS = ("cpu", "paper", "recipe")
"""The shipped policy sets: ``cpu`` (``leap/data/policies/<variant>.pt``, the `cpu` preset: a 40 × 24
image, quick on a CPU), ``paper`` (``leap/data/policies/paper/<variant>.pt``, the paper preset trained
on the GPU before the recipe's fixes: a 200 × 116 image, 0.025 m tiles) and ``recipe``
(``leap/data/policies/recipe/<variant>.pt``, the recipe ablation's winning arm, docs/training.md).
Budgets: each folder's README.md and docs/results.md."""


def shipped_policies(which: str = "cpu") -> dict[str, Path]:
    """The policy files of one shipped set (:data:`SHIPPED_SETS`), by variant; ``{}`` if the
    installation ships none of that set.

    Raises:
        ValueError: ``which`` is not a shipped set.
    """
    from importlib.resources import files

    if which not in SHIPPED_SETS:
        raise ValueError(f"shipped policy set must be one of {', '.join(SHIPPED_SETS)}; got {which!r}")
    root = Path(str(files("leap") / "data" / "policies"))
    if which != "cpu":
        root = root / which
    if not root.is_dir():
        return {}
    return {p.stem: p for p in sorted(root.glob("*.pt"))}


def shipped_name(variant: str, which: str = "cpu") -> str:
    """The ``--checkpoint`` name of a shipped policy: ``shipped:<variant>`` for the ``cpu`` set,
    ``shipped:<set>/<variant>`` for another (:func:`resolve_checkpoint` reads it back)."""
    return f"{SHIPPED_PREFIX}{variant}" if which == "cpu" else f"{SHIPPED_PREFIX}{which}/{variant}"


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """``shipped:<variant>`` (the ``cpu`` set) or ``shipped:<set>/<variant>`` → the packaged policy file;
    any other string is a path.

    Raises:
        ValueError: the name after ``shipped:`` names no shipped policy (the message lists those that exist).
    """
    text = str(path)
    if not text.startswith(SHIPPED_PREFIX):
        return Path(path)
    name = text[len(SHIPPED_PREFIX) :]
    which, sep, variant = name.rpartition("/")
    which = which if sep else "cpu"
    if which not in SHIPPED_SETS:
        raise ValueError(f"no shipped policy set {which!r} in {text!r}; sets: {', '.join(SHIPPED_SETS)}")
    shipped = shipped_policies(which)
    if variant not in shipped:
        have = [shipped_name(v, which)[len(SHIPPED_PREFIX) :] for v in sorted(shipped)]
        raise ValueError(f"no shipped policy {name!r}; shipped ({which} set): {have or 'none'}")
    return shipped[variant]


def load_policy_run(path: str | os.PathLike, *, device: str = "cpu") -> Run:
    """A :class:`Run` from a ``leap-train`` checkpoint or policy file (policy weights + its saved config).

    The environment (image size, variant, sweep parameters, ...) and the tile resolution are the
    checkpoint's; the row name is its variant and the seed its training seed; the run acts with the
    Gaussian mean (:func:`with_action` makes its sampling twin). ``path`` may be
    ``shipped:<variant>`` (:func:`resolve_checkpoint`).

    Raises:
        FileNotFoundError, ValueError: not a readable leap checkpoint.
    """
    from leap.learn.checkpoint import CheckpointError, error_line, load_checkpoint
    from leap.learn.policy import ActorCritic

    path = resolve_checkpoint(path)
    state = load_checkpoint(path, map_location=device)
    missing = [key for key in ("config", "policy", "variant") if key not in state]
    if missing:
        hint = " (a leap-go2 π_loco file? leap-go2 eval-loco reads those)" if "format" in state else ""
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not a leap-train checkpoint or policy file{hint}: it lacks {missing}"
        )
    try:
        cfg = state.get("train_config", state["config"])
        if isinstance(cfg, str):  # checkpoints written before "train_config" existed
            cfg = _train_config_from_repr(cfg)
        variant = str(state["variant"])
        policy = ActorCritic(variant=variant, config=cfg.policy)
        policy.load_state_dict(state["policy"])
    except Exception as e:  # (a foreign or damaged file's content: one line, not a traceback)
        raise CheckpointError(
            f"checkpoint {str(path)!r} does not hold a usable navigation policy: {error_line(e)}"
        ) from None
    policy.to(device)
    # The stall truncation is a training device; evaluation plays the §5 episodes only.
    env = replace(cfg.env_config(), variant=variant, stall_timeout_s=None)
    return Run(
        name=variant,
        seed=int(cfg.seed),
        env=env,
        resolution=float(cfg.tile_resolution),
        make_controller=lambda: PolicyController(policy),
        source=str(path),
        training_seeds=tuple(int(s) for s in cfg.tile_seeds),
        backend=cfg.backend,
        policy=policy,
    )
