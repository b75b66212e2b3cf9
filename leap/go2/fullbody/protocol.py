"""The full-body evaluation protocol (§12, paper Table II): held-out layouts, one batch of Go2s per
layout, optionally in worker processes.

Layouts, spawns and seeds are ``leap-eval``'s (:mod:`leap.learn.evaluate`), and each batch runs
``leap-eval``'s episode loop (:func:`leap.learn.evaluate.run_batch`) on a :class:`.env.FullBodyNavEnv`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap.go2.fullbody.env import FullBodyNavEnv, LocoPolicy
from leap.learn.env import TilePool
from leap.learn.evaluate.episodes import run_batch
from leap.learn.evaluate.protocol import check_families


@dataclass(frozen=True, kw_only=True)
class FullBodyEvalConfig:
    """Sizes and placement of a full-body evaluation (defaults: the paper's Table II protocol, §12)."""

    families: tuple[str, ...] = C.FAMILIES
    """Terrain families evaluated (§2)."""
    layouts: int = 20
    """Held-out layouts per family (tile seeds HELDOUT_SEED_OFFSET + k, as ``leap-eval``'s)."""
    episodes: int = 6
    """Episodes per layout and run: one batch of that many Go2s on the layout's MjModel."""
    difficulty: float = 1.0
    """Spawn distance d (§12: d = 1, the chain start x0*)."""
    eval_seed: int = 0
    """Base seed; layout batch b of a run uses SeedSequence([eval_seed, run seed, b]) as ``leap-eval``."""
    backend: str | None = None
    """leap backend of raycast and belief maps; None: the navigation policy's."""
    device: str = "cpu"
    """Torch device of the navigation tensors and policy (MuJoCo and π_loco run on the CPU)."""
    max_steps: int | None = None
    """Optional cap per episode [control steps] for quick runs (capped episodes count as timeouts)."""
    nthread: int = 1
    """MuJoCo rollout threads per batch."""
    workers: int = 1
    """Processes running layout batches side by side (:func:`evaluate_fullbody`); same outcomes as 1."""

    def __post_init__(self) -> None:
        check_families(self.families)
        if int(self.workers) < 1:
            raise ValueError(f"workers must be ≥ 1, got {self.workers}")
        for name in ("layouts", "episodes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if not 0.0 <= self.difficulty <= 1.0:
            raise ValueError(f"difficulty must lie in [0, 1], got {self.difficulty}")
        if self.max_steps is not None and int(self.max_steps) < 1:
            raise ValueError(f"max_steps must be ≥ 1 or None, got {self.max_steps}")
        if int(self.nthread) < 0:
            raise ValueError(f"nthread must be ≥ 0, got {self.nthread}")


def run_layout(
    run: Any,
    pool: TilePool,
    tile: int,
    rows: Sequence[tuple[str, int, int]],
    *,
    loco: LocoPolicy,
    seed: int,
    difficulty: float = 1.0,
    max_steps: int | None = None,
    nthread: int = 1,
    device: str = "cpu",
) -> list[dict]:
    """Run one layout's episodes to their ends, as one batch of Go2s on that layout's MjModel.

    Args:
        run: The navigation agent (``leap.learn.evaluate.Run``: its env config and controller).
        pool: Tile pool holding the layout.
        tile: The layout's index in ``pool``.
        rows: (family, layout seed, episode index) per episode (one Go2 each).
        loco: π_loco.
        seed: The batch's environment seed (spawn heading, actuation randomisation, sensor noise).
        difficulty: Spawn distance d ∈ [0, 1].
        max_steps: Optional cap [control steps]: episodes still running then are timeouts, ``capped``.
        nthread: MuJoCo rollout threads.
        device: Torch device.

    Returns:
        One outcome dict per row, in row order, with ``leap-eval``'s keys (method, seed, family,
        layout, episode, difficulty, outcome, success, fall, timeout, out_of_tile, capped, steps,
        time_to_goal [s] or None, episode_return, spawn_xy, end_xy), plus ``fall_cause``
        (:func:`.env.fall_cause`; None unless the episode fell).
    """
    n = len(rows)
    if n < 1:
        raise ValueError("rows must hold at least one episode")
    cfg = replace(run.env, num_envs=n, initial_difficulty=float(difficulty), curriculum_step=0.0)
    env = FullBodyNavEnv(cfg, pool, tile=tile, loco=loco, device=device, seed=seed, nthread=nthread)

    def add_fall_cause(outcome: dict, j: int) -> None:
        outcome["fall_cause"] = env.fall_cause_at(j) if outcome["fall"] else None

    try:
        return run_batch(
            run,
            env,
            run.make_controller(),
            rows,
            difficulty=[float(difficulty)] * n,
            max_steps=max_steps,
            on_finish=add_fall_cause,
        )
    finally:
        env.close()


def evaluate_fullbody(
    runs: Sequence[Any],
    config: FullBodyEvalConfig,
    *,
    loco: LocoPolicy,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """The Table II protocol (§12) for every run: ``episodes`` episodes on each of ``layouts``
    held-out layouts per family at d = ``difficulty``, one batch per layout.

    Layouts, spawns and seeds are ``leap-eval``'s: the held-out tiles ``load_heldout_tiles`` (checked
    disjoint from the run's training tiles), NavEnv's spawn at the chain point of d with ψ0 ~ U[−π, π),
    and layout batch b (family-major) seeded SeedSequence([eval_seed, run.seed, b]) — the batches of
    ``leap-eval --batch-size <episodes>``. Each batch depends on nothing but its seed, so with
    ``config.workers`` > 1 the batches run in that many spawned processes (each loads the policies
    from their files and the layouts from the tile cache, which this process fills first) and the
    outcomes are the same as with one.

    Returns:
        Outcome dicts (:func:`run_layout`), runs in order, then families, layouts and episodes.
    """
    from leap.learn.evaluate import check_heldout, heldout_seeds, load_heldout_tiles

    if not runs:
        raise ValueError("runs must hold at least one navigation policy")
    keys = [(r.name, r.seed) for r in runs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"two runs share a (row, seed): {keys}")
    cfg = config
    seeds = heldout_seeds(cfg.layouts)
    tiles: dict[float, list] = {}
    pools: dict[tuple[float, str | None], TilePool] = {}
    jobs: list[_Batch] = []
    for r, run in enumerate(runs):
        check_heldout(seeds, run.training_seeds)
        backend = cfg.backend if cfg.backend is not None else run.backend
        if run.resolution not in tiles:  # solves (and caches) the layouts once, before any worker starts
            tiles[run.resolution] = load_heldout_tiles(
                cfg.families, cfg.layouts, resolution=run.resolution, backend=backend, device=cfg.device
            )
        key = (run.resolution, backend)
        if cfg.workers == 1 and key not in pools:
            pools[key] = TilePool.from_tiles(tiles[run.resolution], backend=backend, device=cfg.device)
        for f, fam in enumerate(cfg.families):
            for k, layout in enumerate(seeds):
                b = f * cfg.layouts + k
                state = np.random.SeedSequence([int(cfg.eval_seed), int(run.seed) % 2**32, b]).generate_state(
                    1
                )
                jobs.append(_Batch(r, backend, b, fam, int(layout), int(state[0])))

    def say(job: _Batch) -> None:
        if progress and job.index % cfg.layouts == 0:
            run = runs[job.run]
            progress(
                f"leap-go2 eval-nav: {run.name} seed {run.seed}: {job.family}, {cfg.layouts} layouts × "
                f"{cfg.episodes} episodes at d = {cfg.difficulty:g}"
            )

    if cfg.workers == 1:
        episodes: list[dict] = []
        for job in jobs:
            say(job)
            run = runs[job.run]
            episodes += _run_batch(run, pools[(run.resolution, job.backend)], job, cfg, loco)
        return episodes
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    sources = [run.source for run in runs]
    if not all(sources) or not loco.source:
        raise ValueError("workers > 1 needs every policy loaded from a file (Run.source, LocoPolicy.source)")
    with ProcessPoolExecutor(
        max_workers=min(cfg.workers, len(jobs)),
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(sources, loco.source, cfg),
    ) as pool:
        futures = [pool.submit(_worker_batch, job) for job in jobs]
        episodes = []
        for job, fut in zip(jobs, futures, strict=True):
            say(job)
            episodes += fut.result()
    return episodes


@dataclass(frozen=True)
class _Batch:
    """One layout batch of :func:`evaluate_fullbody`: run index, backend, pool index b, family,
    layout seed and batch seed."""

    run: int
    backend: str | None
    index: int
    family: str
    layout: int
    seed: int


def _run_batch(
    run: Any, pool: TilePool, job: _Batch, cfg: FullBodyEvalConfig, loco: LocoPolicy
) -> list[dict]:
    return run_layout(
        run,
        pool,
        job.index,
        [(job.family, job.layout, e) for e in range(cfg.episodes)],
        loco=loco,
        seed=job.seed,
        difficulty=cfg.difficulty,
        max_steps=cfg.max_steps,
        nthread=cfg.nthread,
        device=cfg.device,
    )


_WORKER: dict[str, Any] = {}
"""A worker process's policies, config and tile pools (:func:`_init_worker`)."""


def _init_worker(sources: list[str], loco_source: str, cfg: FullBodyEvalConfig) -> None:
    from leap.learn.evaluate import load_policy_run

    torch.set_num_threads(1)
    _WORKER.update(
        runs=[load_policy_run(src, device=cfg.device) for src in sources],
        loco=LocoPolicy.load(loco_source),
        cfg=cfg,
        pools={},
    )


def _worker_batch(job: _Batch) -> list[dict]:
    from leap.learn.evaluate import load_heldout_tiles

    run, cfg = _WORKER["runs"][job.run], _WORKER["cfg"]
    key = (run.resolution, job.backend)
    if key not in _WORKER["pools"]:  # read from the tile cache the parent filled
        tiles = load_heldout_tiles(
            cfg.families, cfg.layouts, resolution=run.resolution, backend=job.backend, device=cfg.device
        )
        _WORKER["pools"][key] = TilePool.from_tiles(tiles, backend=job.backend, device=cfg.device)
    return _run_batch(run, _WORKER["pools"][key], job, cfg, _WORKER["loco"])
