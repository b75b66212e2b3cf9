"""The evaluation protocols (SPEC §12): held-out layouts, :class:`EvalConfig`, :class:`EvalResult`
and :func:`evaluate` (the main protocol and the robustness sweep for every run).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from leap import constants as C
from leap.learn.env import TilePool
from leap.learn.evaluate.episodes import EpisodeTrace, GazeHistogram, run_episodes
from leap.learn.evaluate.runs import Run, with_action

ROBUSTNESS_DIFFICULTIES = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""Spawn distances d of Fig. 5 (§12): 0.1, 0.2, …, 1.0."""

EVAL_ACTIONS = ("mean", "sample", "both")
"""Values of :attr:`EvalConfig.action`: checkpoints act with the Gaussian mean, a sample of it, or
both (every checkpoint run evaluated twice, the sampled rows named ``<variant>+sampled``)."""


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


def check_families(families: Sequence[str]) -> None:
    """Raise ``ValueError`` unless ``families`` is a non-empty, repeat-free subset of ``C.FAMILIES`` (§2)."""
    if not families or any(f not in C.FAMILIES for f in families):
        raise ValueError(f"families must be a non-empty subset of {C.FAMILIES}, got {families}")
    if len(set(families)) != len(families):
        raise ValueError(f"families must not repeat, got {families}")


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
    action: str = "mean"
    """How checkpoint runs act (:data:`EVAL_ACTIONS`): 'mean' (the Gaussian mean, deployment §10),
    'sample' (mean + std · N(0, 1) as in PPO's rollouts; rows ``<variant>+sampled``) or 'both' (each
    checkpoint run twice, paired: same run seed, same spawns). Planner runs are evaluated once."""

    def __post_init__(self) -> None:
        if self.action not in EVAL_ACTIONS:
            raise ValueError(
                f"action must be one of {', '.join(map(repr, EVAL_ACTIONS))}; got {self.action!r}"
            )
        check_families(self.families)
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
    runs: list[Run] = field(default_factory=list)
    """The runs evaluated, in order (:func:`action_runs` of the given ones: sampled twins included)."""


def action_runs(runs: Sequence[Run], action: str) -> list[Run]:
    """The runs an evaluation with ``EvalConfig.action = action`` evaluates.

    'mean': ``runs`` as given; 'sample': each checkpoint run replaced by its sampling twin
    (:func:`~leap.learn.evaluate.runs.with_action`, row ``<name>+sampled``, same seed); 'both': each
    checkpoint run followed by its twin. Planner runs appear once, unchanged, in every mode.

    Raises:
        ValueError: ``action`` is not one of :data:`EVAL_ACTIONS`.
    """
    if action not in EVAL_ACTIONS:
        raise ValueError(f"action must be one of {', '.join(map(repr, EVAL_ACTIONS))}; got {action!r}")
    out: list[Run] = []
    for r in runs:
        if r.policy is None or action == "mean":
            out.append(r)
        elif action == "sample":
            out.append(with_action(r, "sample"))
        else:
            out += [r, with_action(r, "sample")]
    return out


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


def batch_progress(
    progress: Callable[[str], None] | None, label: str
) -> Callable[[int, int, int, int], None] | None:
    """The ``on_batch`` of :func:`run_episodes` that reports each finished batch to ``progress`` as
    ``leap-eval: <label>: batch 3/8 done (120/320 episodes, 45 s)`` (seconds since this call);
    None when ``progress`` is None."""
    if progress is None:
        return None
    start = time.monotonic()

    def on_batch(done: int, batches: int, episodes_done: int, episodes: int) -> None:
        progress(
            f"leap-eval: {label}: batch {done}/{batches} done "
            f"({episodes_done}/{episodes} episodes, {time.monotonic() - start:.0f} s)"
        )

    return on_batch


def evaluate(
    runs: Sequence[Run], config: EvalConfig, *, progress: Callable[[str], None] | None = None
) -> EvalResult:
    """Run the main protocol (and the robustness sweep) for every run (§12).

    Args:
        runs: The agents; rows of the same name are seeds of one table row. ``config.action``
            decides how checkpoint runs act (:func:`action_runs`: with 'both', each is evaluated
            with the mean and, as row ``<name>+sampled`` with the same seed, with sampled actions).
        config: Sizes, seeds, backend, device and action mode.
        progress: Called with a one-line message before each run and protocol and after each
            finished batch of episodes (e.g. ``print``; :func:`batch_progress`).

    Returns:
        The :class:`EvalResult` (its ``runs``: the runs evaluated).
    """
    if not runs:
        raise ValueError("runs must hold at least one run (a checkpoint or the planner)")
    runs = action_runs(runs, config.action)
    keys = [(r.name, r.seed) for r in runs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            f"two runs share a (row, seed): {keys}; give each checkpoint of a variant its own seed"
        )
    cfg = config
    seeds = heldout_seeds(cfg.layouts)
    tiles: dict[float, list] = {}
    pools: dict[tuple[float, str | None], TilePool] = {}
    result = EvalResult(config=cfg, episodes=[], robustness=[], gaze={}, traces={}, tiles=tiles, runs=runs)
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
            on_batch=batch_progress(progress, f"{run.name} seed {run.seed}: main"),
        )
        result.episodes += out
        if first_seed:
            result.traces[run.name] = {(tr.family, tr.episode): tr for tr in traces.values()}
        if cfg.robustness:
            # the whole sweep shares batches: one row per (distance, family, layout, episode), each
            # with its own d (a GPU steps the 10 points at once instead of one after the other)
            rrows = _rows(cfg.families, cfg.robustness_layouts, cfg.robustness_episodes, cfg.layouts)
            if progress:
                progress(
                    f"leap-eval: {run.name} seed {run.seed}: robustness d = {list(cfg.robustness)}, "
                    f"{len(rrows)} episodes each"
                )
            rob, _ = run_episodes(
                run,
                pool,
                rrows * len(cfg.robustness),
                difficulty=[d for d in cfg.robustness for _ in rrows],
                eval_seed=cfg.eval_seed + 1,
                batch_size=cfg.batch_size,
                device=cfg.device,
                max_steps=cfg.max_steps,
                on_batch=batch_progress(progress, f"{run.name} seed {run.seed}: robustness"),
            )
            result.robustness += rob
    return result
