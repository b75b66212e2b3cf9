"""``leap-eval``: the paper's evaluation protocols on held-out layouts (SPEC §12; docs/evaluation.md).

* **Main** (paper Table I): per run (one checkpoint = one training seed, or one seed of the scripted
  planner baseline), ``episodes`` randomized episodes on each of ``layouts`` held-out layouts per
  family at d = 1. Reported: success % per family and their mean, mean ± std over the seeds of a
  row; fall, timeout and out-of-tile rates; median time to goal (successful episodes only).
* **Robustness** (Fig. 5): success, fall and timeout rates against the spawn distance d.
* **Gaze** (Fig. 6): dwell-time histogram of the camera direction (pan, tilt) over all main-protocol
  episodes, one traced episode on a shared tile.
* **Rollouts** (Fig. 4): trajectories on one held-out tile per family and an image strip of one
  episode (depth, both belief maps, the gaze).

Held-out layouts are the tile seeds ``HELDOUT_SEED_OFFSET + k`` (k = 0..layouts−1), disjoint from
``TRAIN_SEEDS`` (§2); a checkpoint whose training tiles overlap them is refused.

Every episode is seeded: a run's environment seed is derived from (eval seed, run seed, chunk), so
two invocations with the same arguments produce identical outcomes, tables and JSON.

Environment hooks: :class:`PinnedNavEnv` pins one tile per environment row (NavEnv's
``tile_assignment``) and keeps the final pose of finished episodes (``info["final_xy"]``); the
curriculum is frozen with ``initial_difficulty = d`` and ``curriculum_step = 0``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.env import NavEnv, TilePool
from leap.learn.env.config import EnvConfig, Variant, cpu_test_config
from leap.learn.planner import PLANNER_PREFIX, ChainPlanner, PlannerConfig

__all__ = [
    "ROBUSTNESS_DIFFICULTIES",
    "VARIANT_ORDER",
    "Controller",
    "EpisodeTrace",
    "EvalConfig",
    "GazeHistogram",
    "PinnedNavEnv",
    "PolicyController",
    "Run",
    "check_heldout",
    "evaluate",
    "heldout_seeds",
    "load_heldout_tiles",
    "load_policy_run",
    "main",
    "markdown_table",
    "planner_runs",
    "run_episodes",
    "summarize",
    "summarize_robustness",
]

VARIANT_ORDER = ("passive", "sweep", "active", "gt")
"""Row order of the paper's Table I (§11)."""
ROBUSTNESS_DIFFICULTIES = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""Spawn distances d of Fig. 5 (§12): 0.1, 0.2, …, 1.0."""
PAN_BINS = 34
"""Gaze histogram: pan bins over [−85°, 85°] (5° each)."""
TILT_BINS = 24
"""Gaze histogram: tilt bins over [−60°, 60°] (5° each)."""
PLANNER_RESOLUTION = 0.1
"""Default tile resolution [m] of planner runs (coarse: quick CPU runs; a checkpoint uses its own)."""
PLANNER_CAMERA = (40, 24)
"""Default image (width, height) [px] of planner runs (``cpu_test_config``'s D435-FOV image)."""


# -- held-out layouts -----------------------------------------------------------------------------
def heldout_seeds(count: int, *, start: int = 0) -> list[int]:
    """Tile seeds of ``count`` held-out layouts: HELDOUT_SEED_OFFSET + start + k (§2, §12).

    Args:
        count: Number of layouts ≥ 1.
        start: First k ≥ 0.

    Returns:
        Seeds, ascending; never in ``leap.constants.TRAIN_SEEDS``.
    """
    if int(count) < 1 or int(start) < 0:
        raise ValueError(f"count must be ≥ 1 and start ≥ 0, got count={count}, start={start}")
    return [C.HELDOUT_SEED_OFFSET + int(start) + k for k in range(int(count))]


def check_heldout(seeds: Sequence[int], training_seeds: Sequence[int] = C.TRAIN_SEEDS) -> None:
    """Raise ``ValueError`` if any evaluation seed is a training seed (held-out means disjoint)."""
    overlap = sorted(set(int(s) for s in seeds) & set(int(s) for s in training_seeds))
    if overlap:
        raise ValueError(
            f"evaluation layouts {overlap[:5]} are training seeds; held-out layouts must be "
            f"disjoint from training (use leap.constants.HELDOUT_SEED_OFFSET + k)"
        )


def load_heldout_tiles(
    families: Sequence[str],
    layouts: int,
    *,
    resolution: float,
    backend: str | None = None,
    device: str | None = None,
) -> list:
    """Solved held-out tiles, family-major: ``families[f]`` layout k is item ``f·layouts + k``.

    Tiles come from ``leap.terrain.cache.load_or_solve_many`` (solved once, then cached on disk;
    cache misses are solved with ``backend`` on ``device``).
    """
    from leap.terrain.cache import load_or_solve_many

    seeds = heldout_seeds(layouts)
    check_heldout(seeds)
    return load_or_solve_many(
        [(f, s) for f in families for s in seeds], resolution=resolution, backend=backend, device=device
    )


# -- the environment with pinned tiles ------------------------------------------------------------
class PinnedNavEnv(NavEnv):
    """A :class:`NavEnv` whose environment row i always plays tile ``pinned[i]`` of the pool.

    Uses NavEnv's ``tile_assignment``; after every step :attr:`end_xy` and :attr:`end_phi` hold the
    body position and φ before that step's in-place resets (``info["final_xy"]``, ``["final_phi"]``).

    Args:
        cfg, pool, backend, device, seed: As for :class:`NavEnv` (``pool`` must be a TilePool).
        pinned: Tile index per environment row, shape (cfg.num_envs,), int64, in [0, T).
    """

    def __init__(
        self,
        cfg: EnvConfig,
        pool: TilePool,
        *,
        pinned: torch.Tensor,
        backend=None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        pinned = torch.as_tensor(pinned, dtype=torch.int64, device=torch.device(device))
        if pinned.shape != (cfg.num_envs,):
            raise ValueError(f"pinned must have shape ({cfg.num_envs},), got {tuple(pinned.shape)}")
        if bool((pinned < 0).any()) or bool((pinned >= pool.num_tiles).any()):
            raise ValueError(f"pinned tile indices must lie in [0, {pool.num_tiles})")
        super().__init__(cfg, pool, backend=backend, device=device, seed=seed, tile_assignment=pinned)
        self.end_xy = self.xy.clone()
        self.end_phi = self.phi.clone()

    def step(self, actions: torch.Tensor):
        out = super().step(actions)
        self.end_xy, self.end_phi = out[4]["final_xy"], out[4]["final_phi"]
        return out


# -- controllers ----------------------------------------------------------------------------------
class Controller(Protocol):
    """What drives an evaluation environment: a trained policy or the scripted planner."""

    def reset(self, env: NavEnv, mask: torch.Tensor) -> None:
        """The environments in ``mask`` (N,) bool start new episodes."""

    def act(self, env: NavEnv, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Raw actions, shape (N, 4), float32, on ``env.device``."""


class PolicyController:
    """Deterministic actor of a trained ``ActorCritic`` (the Gaussian mean, §10 deployment).

    Args:
        policy: The trained actor-critic (evaluation mode is set here).
    """

    def __init__(self, policy: torch.nn.Module) -> None:
        self.policy = policy.eval()

    def reset(self, env: NavEnv, mask: torch.Tensor) -> None:
        """Stateless: nothing to forget."""

    @torch.no_grad()
    def act(self, env: NavEnv, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.policy.act_deterministic(obs).float()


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

    @property
    def variant(self) -> Variant:
        return self.env.variant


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


def _train_config_from_repr(text: str):
    """Rebuild the ``TrainConfig`` a checkpoint stores as ``repr(cfg)``.

    Enum members print as ``<Variant.ACTIVE: 'active'>``; they are replaced by their value (the
    configs accept the plain string). Evaluated with only the config classes in scope; the
    checkpoint itself is a pickle of our own training output (``load_checkpoint``).
    """
    from leap.learn.config import TrainConfig
    from leap.learn.policy import PolicyConfig

    text = re.sub(r"<\w+\.\w+: ('[^']*')>", r"\1", text)
    scope = {
        "TrainConfig": TrainConfig,
        "PolicyConfig": PolicyConfig,
        "EnvConfig": EnvConfig,
        "Intrinsics": Intrinsics,
        "inf": math.inf,
        "nan": math.nan,
    }
    cfg = eval(text, {"__builtins__": {}}, scope)
    if not isinstance(cfg, TrainConfig):
        raise ValueError("the checkpoint's 'config' is not a TrainConfig repr")
    return cfg


SHIPPED_PREFIX = "shipped:"
"""``--checkpoint shipped:<variant>`` names a policy file shipped in the package (``leap/data/policies``)."""


def shipped_policies() -> dict[str, Path]:
    """The policy files shipped in the package, by variant (``leap/data/policies/<variant>.pt``;
    their training budgets are in ``leap/data/policies/README.md`` and docs/results.md)."""
    from importlib.resources import files

    root = Path(str(files("leap") / "data" / "policies"))
    if not root.is_dir():
        return {}
    return {p.stem: p for p in sorted(root.glob("*.pt"))}


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """``shipped:<variant>`` → the packaged policy file; any other string is a path.

    Raises:
        ValueError: ``shipped:<name>`` names no shipped policy (the message lists those that exist).
    """
    text = str(path)
    if not text.startswith(SHIPPED_PREFIX):
        return Path(path)
    name = text[len(SHIPPED_PREFIX) :]
    shipped = shipped_policies()
    if name not in shipped:
        raise ValueError(f"no shipped policy {name!r}; shipped: {sorted(shipped) or 'none'}")
    return shipped[name]


def load_policy_run(path: str | os.PathLike, *, device: str = "cpu") -> Run:
    """A :class:`Run` from a ``leap-train`` checkpoint or policy file (policy weights + its saved config).

    The environment (image size, variant, sweep parameters, ...) and the tile resolution are the
    checkpoint's; the row name is its variant and the seed its training seed. ``path`` may be
    ``shipped:<variant>`` (:func:`resolve_checkpoint`).

    Raises:
        FileNotFoundError, ValueError: not a readable leap checkpoint.
    """
    from leap.learn.checkpoint import load_checkpoint
    from leap.learn.policy import ActorCritic

    path = resolve_checkpoint(path)
    state = load_checkpoint(path, map_location=device)
    for key in ("config", "policy", "variant"):
        if key not in state:
            raise ValueError(f"checkpoint {str(path)!r} lacks {key!r}")
    cfg = state.get("train_config", state["config"])
    if isinstance(cfg, str):  # checkpoints written before "train_config" existed
        cfg = _train_config_from_repr(cfg)
    variant = str(state["variant"])
    policy = ActorCritic(variant=variant, config=cfg.policy)
    policy.load_state_dict(state["policy"])
    policy.to(device)
    env = replace(cfg.env_config(), variant=variant)
    return Run(
        name=variant,
        seed=int(cfg.seed),
        env=env,
        resolution=float(cfg.tile_resolution),
        make_controller=lambda: PolicyController(policy),
        source=str(path),
        training_seeds=tuple(int(s) for s in cfg.tile_seeds),
        backend=cfg.backend,
    )


# -- recorders ------------------------------------------------------------------------------------
class GazeHistogram:
    """Dwell time of the camera direction (pan, tilt), accumulated per control step (§12, Fig. 6).

    Bins: PAN_BINS × TILT_BINS over pan ∈ [−85°, 85°], tilt ∈ [−60°, 60°] (the gimbal range, §6).
    """

    def __init__(self) -> None:
        self.counts = np.zeros((TILT_BINS, PAN_BINS), np.int64)
        """Control steps spent per bin, shape (TILT_BINS, PAN_BINS) (row = tilt, low to high)."""

    def add(self, pan: torch.Tensor, tilt: torch.Tensor) -> None:
        """Count one control step for each (pan, tilt) [rad], shapes (M,)."""
        p = pan.detach().cpu().numpy().astype(np.float64)
        t = tilt.detach().cpu().numpy().astype(np.float64)
        ip = np.clip(np.floor((p + C.PAN_LIMIT) / (2 * C.PAN_LIMIT) * PAN_BINS), 0, PAN_BINS - 1).astype(int)
        it = np.clip(np.floor((t + C.TILT_LIMIT) / (2 * C.TILT_LIMIT) * TILT_BINS), 0, TILT_BINS - 1).astype(
            int
        )
        np.add.at(self.counts, (it, ip), 1)

    def merge(self, other: GazeHistogram) -> None:
        self.counts += other.counts

    def density(self) -> np.ndarray:
        """Dwell-time fractions, shape (TILT_BINS, PAN_BINS), float64, summing to 1 (zeros if empty)."""
        total = self.counts.sum()
        return self.counts / total if total else np.zeros(self.counts.shape)


@dataclass(kw_only=True)
class EpisodeTrace:
    """Per-step record of one episode (poses from the start to the step before the end)."""

    family: str
    layout: int
    episode: int
    tile: int
    """Index of the episode's tile in the pool it ran on."""
    xy: list = field(default_factory=list)
    """Body centre per step [m], each (2,)."""
    yaw: list = field(default_factory=list)
    z: list = field(default_factory=list)
    rot: list = field(default_factory=list)
    """Body-to-world rotation per step, each (3, 3)."""
    pan: list = field(default_factory=list)
    tilt: list = field(default_factory=list)
    bm_fine: list = field(default_factory=list)
    """Fine belief (μ̂ [m], n_c) per step, each (2, 32, 32) (only when maps are recorded)."""
    bm_coarse: list = field(default_factory=list)
    """Coarse belief (μ̂ [m], n_c) per step, each (2, 32, 32) (only when maps are recorded)."""
    marker_z: float = math.nan
    """Goal-marker centre height [m] of the episode (§7)."""
    end_xy: tuple[float, float] | None = None
    """Final body position [m] (where a fall happened)."""
    outcome: str = ""
    """'success', 'fall' or 'timeout'."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step lists as stacked arrays (T, ...)."""
        out = {k: np.asarray(getattr(self, k), np.float32) for k in ("xy", "yaw", "z", "pan", "tilt")}
        if self.rot:
            out["rot"] = np.asarray(self.rot, np.float32)
        return out


# -- the episode runner ---------------------------------------------------------------------------
def _outcome_name(success: bool, fall: bool, timeout: bool) -> str:
    return "success" if success else "fall" if fall else "timeout" if timeout else "unfinished"


def run_episodes(
    run: Run,
    pool: TilePool,
    rows: Sequence[tuple[str, int, int, int]],
    *,
    difficulty: float,
    eval_seed: int,
    batch_size: int,
    device: str,
    max_steps: int | None = None,
    gaze: GazeHistogram | None = None,
    trace: Sequence[int] = (),
    trace_maps: Sequence[int] = (),
) -> tuple[list[dict], dict[int, EpisodeTrace]]:
    """Run one episode per row to its end, in batches of environments.

    Args:
        run: The agent and its environment configuration.
        pool: Tile pool holding every tile the rows name.
        rows: (family, layout seed, episode index, pool tile index) per episode.
        difficulty: Spawn distance d ∈ [0, 1] of every episode (the curriculum is frozen).
        eval_seed: Base seed; batch b of this run uses SeedSequence([eval_seed, run.seed, b]).
        batch_size: Environments stepped at once (≥ 1).
        device: Torch device (the pool's; the pool's backend steps the environments).
        max_steps: Optional cap [control steps] for quick runs: episodes still running then are
            recorded as timeouts with ``capped = True``. None: the §5 budget alone.
        gaze: Histogram to add every control step's (pan, tilt) of running episodes to.
        trace: Row indices whose poses are recorded per step.
        trace_maps: Row indices (a subset of ``trace``) whose belief maps are recorded too.

    Returns:
        ``(outcomes, traces)``: one dict per row (in row order; keys in docs/evaluation.md) and
        the :class:`EpisodeTrace` of each traced row.
    """
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be ≥ 1, got {batch_size}")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps must be ≥ 1 or None, got {max_steps}")
    outcomes: list[dict | None] = [None] * len(rows)
    traces: dict[int, EpisodeTrace] = {}
    trace, trace_maps = set(int(i) for i in trace), set(int(i) for i in trace_maps)
    for b, lo in enumerate(range(0, len(rows), int(batch_size))):
        chunk = list(range(lo, min(lo + int(batch_size), len(rows))))
        n = len(chunk)
        seed = int(np.random.SeedSequence([int(eval_seed), int(run.seed) % 2**32, b]).generate_state(1)[0])
        cfg = replace(run.env, num_envs=n, initial_difficulty=float(difficulty), curriculum_step=0.0)
        pinned = torch.tensor([rows[i][3] for i in chunk], dtype=torch.int64)
        env = PinnedNavEnv(cfg, pool, pinned=pinned, device=device, seed=seed)
        ctrl = run.make_controller()
        obs = env.reset()
        running = torch.ones(n, dtype=torch.bool, device=env.device)
        ctrl.reset(env, running.clone())
        spawn = env.xy.clone()
        local = {
            j: traces.setdefault(
                i, EpisodeTrace(family=rows[i][0], layout=rows[i][1], episode=rows[i][2], tile=rows[i][3])
            )
            for j, i in enumerate(chunk)
            if i in trace
        }
        steps = 0
        while bool(running.any()):
            if gaze is not None:
                gaze.add(env.pan[running], env.tilt[running])
            for j, tr in local.items():
                if bool(running[j]):
                    _record_step(tr, env, obs, j, maps=chunk[j] in trace_maps)
            actions = ctrl.act(env, obs)
            obs, _, _, _, info = env.step(actions)
            steps += 1
            done = info["done"] & running
            capped = max_steps is not None and steps >= int(max_steps)
            finish = running.clone() if capped else done
            for j in finish.nonzero()[:, 0].tolist():
                ended = bool(done[j])
                end_xy = (env.end_xy[j] if ended else env.xy[j]).tolist()
                s, f, t = (bool(info[k][j]) and ended for k in ("success", "fall", "timeout"))
                if not ended:
                    t = True
                fam, layout, ep, _ = rows[chunk[j]]
                outcomes[chunk[j]] = {
                    "method": run.name,
                    "seed": run.seed,
                    "family": fam,
                    "layout": layout,
                    "episode": ep,
                    "difficulty": float(difficulty),
                    "outcome": _outcome_name(s, f, t),
                    "success": s,
                    "fall": f,
                    "timeout": t,
                    "out_of_tile": bool(info["out_of_tile"][j]) and ended and f,
                    "capped": not ended,
                    "steps": int(info["episode_length"][j]) if ended else steps,
                    "time_to_goal": round(int(info["episode_length"][j]) * cfg.dt, 6) if s else None,
                    "episode_return": float(info["episode_return"][j]) if ended else None,
                    "spawn_xy": [round(v, 6) for v in spawn[j].tolist()],
                    "end_xy": [round(v, 6) for v in end_xy],
                }
                if j in local:
                    local[j].end_xy = tuple(end_xy)
                    local[j].outcome = outcomes[chunk[j]]["outcome"]
            running &= ~finish
            ctrl.reset(env, info["done"])
    return [o for o in outcomes if o is not None], traces


def _record_step(tr: EpisodeTrace, env: NavEnv, obs: dict[str, torch.Tensor], j: int, *, maps: bool) -> None:
    if not tr.xy:
        tr.marker_z = float(env.marker_z[j])
    tr.xy.append(env.xy[j].tolist())
    tr.yaw.append(float(env.yaw[j]))
    tr.z.append(float(env.z[j]))
    tr.rot.append(env.rot[j].tolist())
    tr.pan.append(float(env.pan[j]))
    tr.tilt.append(float(env.tilt[j]))
    if maps:
        for key in ("bm_fine", "bm_coarse"):
            getattr(tr, key).append(obs[key][j, [0, 2]].detach().cpu().numpy().astype(np.float32))


# -- protocols ------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """Sizes and placement of an evaluation (defaults: the paper's main protocol, §12)."""

    families: tuple[str, ...] = C.FAMILIES
    """Terrain families evaluated (§2)."""
    layouts: int = 100
    """Held-out layouts per family (seeds HELDOUT_SEED_OFFSET + k)."""
    episodes: int = 4
    """Randomized episodes per layout and run."""
    difficulty: float = 1.0
    """Spawn distance d of the main protocol (§12: d = 1, the chain's far end)."""
    robustness: tuple[float, ...] = ROBUSTNESS_DIFFICULTIES
    """Spawn distances of the robustness sweep (Fig. 5); empty: skip it."""
    robustness_layouts: int = 10
    """Held-out layouts per family for each robustness point (the first of the main layouts)."""
    robustness_episodes: int = 2
    """Episodes per layout for each robustness point."""
    rollout_episodes: int = 4
    """Trajectories drawn per family in the rollout figure (the first layout's first episodes)."""
    eval_seed: int = 0
    """Base seed of the episode randomization."""
    batch_size: int = 64
    """Environments stepped at once."""
    backend: str | None = None
    """leap backend ('numpy', 'taichi', 'warp'); None: the checkpoint's, else the default."""
    device: str = "cpu"
    """Torch device of environments and policies."""
    max_steps: int | None = None
    """Optional per-episode cap [control steps] for quick runs (capped episodes count as timeouts)."""

    def __post_init__(self) -> None:
        if not self.families or any(f not in C.FAMILIES for f in self.families):
            raise ValueError(f"families must be a non-empty subset of {C.FAMILIES}, got {self.families}")
        if len(set(self.families)) != len(self.families):
            raise ValueError(f"families must not repeat, got {self.families}")
        for name in (
            "layouts",
            "episodes",
            "robustness_layouts",
            "robustness_episodes",
            "rollout_episodes",
            "batch_size",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if self.robustness_layouts > self.layouts:
            raise ValueError(
                f"robustness_layouts ({self.robustness_layouts}) must be ≤ layouts ({self.layouts})"
            )
        for d in (self.difficulty, *self.robustness):
            if not 0.0 <= d <= 1.0:
                raise ValueError(f"spawn distances must lie in [0, 1], got {d}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be ≥ 1 or None, got {self.max_steps}")


@dataclass(kw_only=True)
class EvalResult:
    """Everything :func:`evaluate` measured (inputs of the tables, figures and JSON)."""

    config: EvalConfig
    episodes: list[dict]
    """Main-protocol outcomes, one dict per episode."""
    robustness: list[dict]
    """Robustness outcomes, one dict per episode (``difficulty`` set)."""
    gaze: dict[str, GazeHistogram]
    """Dwell-time histogram per row name (all seeds)."""
    traces: dict[str, dict[tuple[str, int], EpisodeTrace]]
    """Per row name (first seed): traces keyed by (family, episode) on each family's first layout."""
    tiles: dict[float, list]
    """Held-out solved tiles per resolution, family-major."""


def _rows(
    families: Sequence[str], layouts: int, episodes: int, total_layouts: int
) -> list[tuple[str, int, int, int]]:
    seeds = heldout_seeds(layouts)
    return [
        (fam, s, e, f * total_layouts + k)
        for f, fam in enumerate(families)
        for k, s in enumerate(seeds)
        for e in range(episodes)
    ]


def evaluate(
    runs: Sequence[Run], config: EvalConfig, *, progress: Callable[[str], None] | None = None
) -> EvalResult:
    """Run the main protocol (and the robustness sweep) for every run (§12).

    Args:
        runs: The agents; rows of the same name are seeds of one table row.
        config: Sizes, seeds, backend and device.
        progress: Called with a one-line message before each run and protocol (e.g. ``print``).

    Returns:
        The :class:`EvalResult`.
    """
    if not runs:
        raise ValueError("runs must hold at least one run (a checkpoint or the planner)")
    keys = [(r.name, r.seed) for r in runs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            f"two runs share a (row, seed): {keys}; give each checkpoint of a variant its own seed"
        )
    cfg = config
    seeds = heldout_seeds(cfg.layouts)
    tiles: dict[float, list] = {}
    pools: dict[tuple[float, str | None], TilePool] = {}
    result = EvalResult(config=cfg, episodes=[], robustness=[], gaze={}, traces={}, tiles=tiles)
    for run in runs:
        check_heldout(seeds, run.training_seeds)
        backend = cfg.backend if cfg.backend is not None else run.backend
        if run.resolution not in tiles:
            tiles[run.resolution] = load_heldout_tiles(
                cfg.families, cfg.layouts, resolution=run.resolution, backend=backend, device=cfg.device
            )
        key = (run.resolution, backend)
        if key not in pools:
            pools[key] = TilePool.from_tiles(tiles[run.resolution], backend=backend, device=cfg.device)
        pool = pools[key]
        rows = _rows(cfg.families, cfg.layouts, cfg.episodes, cfg.layouts)
        first_seed = run.name not in result.traces
        trace = (
            [i for i, (_, _, e, t) in enumerate(rows) if t % cfg.layouts == 0 and e < cfg.rollout_episodes]
            if first_seed
            else []
        )
        trace_maps = trace[:1]
        if progress:
            progress(
                f"leap-eval: {run.name} seed {run.seed}: main protocol, {len(rows)} episodes at d = {cfg.difficulty}"
            )
        gaze = result.gaze.setdefault(run.name, GazeHistogram())
        out, traces = run_episodes(
            run,
            pool,
            rows,
            difficulty=cfg.difficulty,
            eval_seed=cfg.eval_seed,
            batch_size=cfg.batch_size,
            device=cfg.device,
            max_steps=cfg.max_steps,
            gaze=gaze,
            trace=trace,
            trace_maps=trace_maps,
        )
        result.episodes += out
        if first_seed:
            result.traces[run.name] = {(tr.family, tr.episode): tr for tr in traces.values()}
        for d in cfg.robustness:
            rrows = _rows(cfg.families, cfg.robustness_layouts, cfg.robustness_episodes, cfg.layouts)
            if progress:
                progress(f"leap-eval: {run.name} seed {run.seed}: robustness d = {d}, {len(rrows)} episodes")
            rob, _ = run_episodes(
                run,
                pool,
                rrows,
                difficulty=d,
                eval_seed=cfg.eval_seed + 1,
                batch_size=cfg.batch_size,
                device=cfg.device,
                max_steps=cfg.max_steps,
            )
            result.robustness += rob
    return result


# -- summaries ------------------------------------------------------------------------------------
def _row_order(names: Sequence[str]) -> list[str]:
    """Rows in Table I order: passive, sweep, active, gt; then the planner rows in the same gaze order."""

    def key(name: str) -> tuple[int, int, str]:
        base = name[len(PLANNER_PREFIX) :] if name.startswith(PLANNER_PREFIX) else name
        idx = VARIANT_ORDER.index(base) if base in VARIANT_ORDER else len(VARIANT_ORDER)
        return (int(name.startswith(PLANNER_PREFIX)), idx, name)

    return sorted(set(names), key=key)


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population standard deviation (ddof = 0, NumPy's default) over seeds."""
    v = np.asarray(values, np.float64)
    return float(v.mean()), float(v.std())


def summarize(episodes: Sequence[dict], families: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Table I statistics per row (§12).

    Per seed: success % per family (over its layouts × episodes) and the mean over families; fall,
    timeout and out-of-tile % and the median time to goal [s] over that seed's successful
    episodes (all families). Per row: mean and std over seeds of each.

    Args:
        episodes: Outcome dicts of :func:`run_episodes`.
        families: Column order.

    Returns:
        ``{row: {"seeds": [...], "success": {family|"mean": (mean, std)}, "fall": (m, s),
        "timeout": (m, s), "out_of_tile": (m, s), "median_time_to_goal": (m, s) or None,
        "episodes": count, "per_seed": {seed: {...}}}}``; rates in %.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in _row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        per_seed: dict[int, dict[str, Any]] = {}
        for seed in sorted(set(e["seed"] for e in mine)):
            eps = [e for e in mine if e["seed"] == seed]
            fam_rate = {}
            for fam in families:
                fe = [e for e in eps if e["family"] == fam]
                if not fe:
                    raise ValueError(f"row {name!r} seed {seed} has no episode on family {fam!r}")
                fam_rate[fam] = 100.0 * sum(e["success"] for e in fe) / len(fe)
            times = [e["time_to_goal"] for e in eps if e["success"]]
            per_seed[seed] = {
                "success": {**fam_rate, "mean": float(np.mean([fam_rate[f] for f in families]))},
                "fall": 100.0 * sum(e["fall"] for e in eps) / len(eps),
                "timeout": 100.0 * sum(e["timeout"] for e in eps) / len(eps),
                "out_of_tile": 100.0 * sum(e["out_of_tile"] for e in eps) / len(eps),
                "median_time_to_goal": float(np.median(times)) if times else None,
                "episodes": len(eps),
            }
        seeds = list(per_seed)
        stats: dict[str, Any] = {
            "seeds": seeds,
            "per_seed": per_seed,
            "episodes": len(mine),
            "success": {
                k: _mean_std([per_seed[s]["success"][k] for s in seeds]) for k in (*families, "mean")
            },
        }
        for k in ("fall", "timeout", "out_of_tile"):
            stats[k] = _mean_std([per_seed[s][k] for s in seeds])
        times = [
            per_seed[s]["median_time_to_goal"]
            for s in seeds
            if per_seed[s]["median_time_to_goal"] is not None
        ]
        stats["median_time_to_goal"] = _mean_std(times) if times else None
        out[name] = stats
    return out


def summarize_robustness(episodes: Sequence[dict]) -> dict[str, dict[float, dict[str, tuple[float, float]]]]:
    """Fig. 5 statistics: per row and spawn distance d, success / fall / timeout % (mean, std over seeds)."""
    out: dict[str, dict[float, dict[str, tuple[float, float]]]] = {}
    for name in _row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        out[name] = {}
        for d in sorted(set(e["difficulty"] for e in mine)):
            at = [e for e in mine if e["difficulty"] == d]
            seeds = sorted(set(e["seed"] for e in at))
            rates = {
                k: _mean_std([100.0 * np.mean([e[k] for e in at if e["seed"] == s]) for s in seeds])
                for k in ("success", "fall", "timeout")
            }
            out[name][d] = rates
    return out


def _pm(ms: tuple[float, float] | None, digits: int = 1) -> str:
    return "—" if ms is None else f"{ms[0]:.{digits}f} ± {ms[1]:.{digits}f}"


def _label(name: str) -> str:
    labels = {"passive": "Passive", "sweep": "Sweep", "active": "Active (**LEAP**)", "gt": "GT (oracle)"}
    if name.startswith(PLANNER_PREFIX):
        return f"`{name}` (scripted baseline)"
    return labels.get(name, name)


def markdown_table(
    summary: dict[str, dict[str, Any]], families: Sequence[str], *, config: EvalConfig | None = None
) -> str:
    """Table I in Markdown: success % (mean ± std over seeds) per family and mean, then the
    fall / timeout / out-of-tile rates and the median time to goal of each row."""
    lines = []
    if config is not None:
        lines.append(
            f"Goal-reach success (%) on held-out layouts: mean ± std over seeds; per seed, "
            f"{config.episodes} randomized episodes on each of {config.layouts} layouts per family "
            f"at d = {config.difficulty:g}."
        )
        lines.append("")
    head = ["", *[f"`{f}`" for f in families], "*mean*", "seeds"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * (len(head) - 1)) + "|")
    for name, st in summary.items():
        cells = [
            _label(name),
            *[_pm(st["success"][f]) for f in families],
            _pm(st["success"]["mean"]),
            str(len(st["seeds"])),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Failure modes (% of all episodes) and median time to goal (s, successful episodes; "
        "mean ± std over seeds of the per-seed median).",
        "",
    ]
    lines.append("| | fall | timeout | out of tile | median time to goal (s) | episodes |")
    lines.append("|---|:---:|:---:|:---:|:---:|:---:|")
    for name, st in summary.items():
        lines.append(
            f"| {_label(name)} | {_pm(st['fall'])} | {_pm(st['timeout'])} | {_pm(st['out_of_tile'])} | "
            f"{_pm(st['median_time_to_goal'])} | {st['episodes']} |"
        )
    if any(n.startswith(PLANNER_PREFIX) for n in summary):
        lines += [
            "",
            f"`{PLANNER_PREFIX}*` rows are the privileged scripted planner (it follows the true φ's "
            "waypoint chain); a pipeline check, not a LEAP result.",
        ]
    return "\n".join(lines) + "\n"


# -- output ---------------------------------------------------------------------------------------
def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same directory and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def results_json(result: EvalResult, runs: Sequence[Run]) -> str:
    """The JSON document: settings, runs, summaries, gaze histograms and every episode's outcome."""
    cfg = result.config
    doc = {
        "protocol": "SPEC §12",
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "heldout_seeds": heldout_seeds(cfg.layouts),
        "runs": [
            {
                "name": r.name,
                "seed": r.seed,
                "source": r.source,
                "variant": r.variant.value,
                "resolution": r.resolution,
                "camera": [r.env.camera.width, r.env.camera.height],
            }
            for r in runs
        ],
        "summary": summarize(result.episodes, cfg.families),
        "robustness_summary": {
            n: {str(d): v for d, v in s.items()} for n, s in summarize_robustness(result.robustness).items()
        },
        "gaze_dwell": {
            n: {
                "pan_range_deg": [-85, 85],
                "tilt_range_deg": [-60, 60],
                "counts_tilt_by_pan": h.counts.tolist(),
            }
            for n, h in result.gaze.items()
        },
        "episodes": result.episodes,
        "robustness_episodes": result.robustness,
    }
    return json.dumps(_json_safe(doc), indent=1, sort_keys=False) + "\n"


def write_outputs(result: EvalResult, runs: Sequence[Run], out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``table.md``, ``results.json`` and the figures into ``out_dir``; return their paths."""
    from leap.learn import figures

    out = Path(out_dir)
    cfg = result.config
    paths = {
        "table": write_text_atomic(
            out / "table.md",
            markdown_table(summarize(result.episodes, cfg.families), cfg.families, config=cfg),
        ),
        "json": write_text_atomic(out / "results.json", results_json(result, runs)),
    }
    if result.robustness:
        paths["robustness"] = figures.plot_robustness(
            summarize_robustness(result.robustness), out / "robustness.png"
        )
    shared = (cfg.families[0], 0)
    paths["gaze"] = figures.plot_gaze(
        {n: h.density() for n, h in result.gaze.items()},
        {n: t[shared] for n, t in result.traces.items() if shared in t},
        out / "gaze.png",
    )
    # Fig. 4 and the strip show one row: the learned gaze if present, else the planner's active gaze.
    shown = next(
        (n for n in ("active", "gt", f"{PLANNER_PREFIX}active") if n in result.traces),
        next(iter(result.traces)),
    )
    run = next(r for r in runs if r.name == shown)
    tiles = result.tiles[run.resolution]
    layout_tiles = {fam: tiles[f * cfg.layouts] for f, fam in enumerate(cfg.families)}
    paths["rollouts"] = figures.plot_rollouts(
        layout_tiles, result.traces[shown], out / "rollouts.png", title=shown
    )
    paths["episode"] = figures.plot_episode_strip(
        result.traces[shown][shared],
        run,
        tiles[0],
        out / "episode.png",
        backend=cfg.backend if cfg.backend is not None else run.backend,
        title=shown,
    )
    return paths


# -- command line ---------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="leap-eval",
        description="Evaluate LEAP checkpoints (or the scripted planner baseline) on held-out layouts "
        "(SPEC §12): Table I, Fig. 4–6 and every episode's outcome as JSON.",
    )
    p.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="PATH",
        help="leap-train checkpoint or policy file (repeat: one per training seed and/or variant); "
        "shipped:<variant> picks a policy shipped in the package",
    )
    p.add_argument(
        "--shipped",
        action="store_true",
        help="evaluate every policy shipped in the package (leap/data/policies)",
    )
    p.add_argument("--planner", action="store_true", help="evaluate the scripted privileged planner baseline")
    p.add_argument(
        "--planner-gaze",
        nargs="+",
        default=["passive", "sweep", "active"],
        choices=["passive", "sweep", "active"],
        help="planner gaze modes (rows planner-<gaze>)",
    )
    p.add_argument(
        "--seeds", nargs="+", type=int, default=[0], help="planner seeds (one run per gaze and seed)"
    )
    p.add_argument("--families", nargs="+", default=list(C.FAMILIES), choices=list(C.FAMILIES))
    p.add_argument("--layouts", type=int, default=100, help="held-out layouts per family")
    p.add_argument("--episodes", type=int, default=4, help="episodes per layout and run")
    p.add_argument("--difficulty", type=float, default=1.0, help="spawn distance d of the main protocol")
    p.add_argument(
        "--robustness",
        nargs="*",
        type=float,
        default=list(ROBUSTNESS_DIFFICULTIES),
        help="spawn distances of Fig. 5 (none: skip)",
    )
    p.add_argument(
        "--robustness-layouts",
        type=int,
        default=None,
        help="layouts per family per robustness point (default min(10, layouts))",
    )
    p.add_argument(
        "--robustness-episodes", type=int, default=2, help="episodes per layout per robustness point"
    )
    p.add_argument(
        "--rollout-episodes",
        type=int,
        default=None,
        help="trajectories per family in Fig. 4 (default: episodes)",
    )
    p.add_argument("--resolution", type=float, default=PLANNER_RESOLUTION, help="planner tile resolution [m]")
    p.add_argument(
        "--camera",
        type=int,
        nargs=2,
        default=list(PLANNER_CAMERA),
        metavar=("W", "H"),
        help="planner image size [px] (D435 field of view)",
    )
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=64, help="environments stepped at once")
    p.add_argument(
        "--backend", default=None, help="leap backend: numpy, taichi, warp (default: the checkpoint's)"
    )
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, ...)")
    p.add_argument(
        "--max-steps", type=int, default=None, help="quick-run cap per episode [steps] (counts as timeout)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--out", default="out/eval", help="output directory")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``leap-eval``; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.shipped:
        shipped = shipped_policies()
        if not shipped:
            _parser().error("--shipped: this installation ships no policies (leap/data/policies is empty)")
        args.checkpoint = [*args.checkpoint, *(f"{SHIPPED_PREFIX}{v}" for v in shipped)]
    if not args.checkpoint and not args.planner:
        _parser().error("give at least one --checkpoint PATH, --shipped, or --planner")
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        cfg = EvalConfig(
            families=tuple(args.families),
            layouts=args.layouts,
            episodes=args.episodes,
            difficulty=args.difficulty,
            robustness=tuple(args.robustness),
            robustness_layouts=args.robustness_layouts or min(10, args.layouts),
            robustness_episodes=args.robustness_episodes,
            rollout_episodes=args.rollout_episodes or args.episodes,
            eval_seed=args.eval_seed,
            batch_size=args.batch_size,
            backend=args.backend,
            device=args.device,
            max_steps=args.max_steps,
        )
        runs = [load_policy_run(p, device=args.device) for p in args.checkpoint]
        if args.planner:
            runs += planner_runs(
                args.planner_gaze, args.seeds, resolution=args.resolution, camera=tuple(args.camera)
            )
        say = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
        result = evaluate(runs, cfg, progress=say)
        paths = write_outputs(result, runs, args.out)
    except (ValueError, FileNotFoundError) as e:
        print(f"leap-eval: error: {e}", file=sys.stderr)
        return 2
    print(markdown_table(summarize(result.episodes, cfg.families), cfg.families, config=cfg))
    for k, p in paths.items():
        print(f"{k}: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
