"""``leap-bench env``: environment steps/s of :class:`leap.learn.env.NavEnv` with random actions."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from leap import constants as C
from leap.bench.common import Common, NoProgress, check_cuda_graphs
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure


@dataclass(frozen=True, kw_only=True)
class EnvBench(Common):
    """Environment steps with random actions (depth, belief, dynamics, reward, resets)."""

    envs: int = 4096
    """Environments."""
    steps: int = 20
    """Control steps per timed call."""
    width: int = C.CAMERA_WIDTH
    """Image width [px]."""
    height: int = C.CAMERA_HEIGHT
    """Image height [px]."""
    families: tuple[str, ...] = C.FAMILIES
    """One training tile (seed 0) of each family is in the pool."""
    resolution: float = C.TILE_RESOLUTION
    """Tile resolution [m]; tiles are solved (or loaded from the cache) with the measured backend."""
    cuda_graphs: bool = False
    """Replay each step's core as a CUDA graph (``NavEnv(cuda_graphs=True)``, ``leap-train
    --cuda-graphs``; CUDA and the warp backend); run once with and once without to compare."""


def random_steps(env, gen, count: int) -> None:
    """``count`` environment steps with standard-normal raw actions, with value checks off as in
    training's rollout (the finiteness check of the actions is a host sync per step)."""
    import torch

    from leap._arrays import finite_checks

    with finite_checks(False):
        for _ in range(count):
            env.step(torch.randn((env.num_envs, env.action_dim), generator=gen, device=env.device))


def run(cfg: EnvBench, progress=None) -> list[dict]:
    progress = NoProgress() if progress is None else progress
    import torch

    from leap.camera import Intrinsics
    from leap.learn.env import NavEnv, TilePool, default_config
    from leap.terrain.cache import load_or_solve

    rows = []
    for name in cfg.backends:
        progress.set_description(f"env {name}")
        tiles = [
            load_or_solve(f, 0, resolution=cfg.resolution, backend=name, device=cfg.device)
            for f in cfg.families
        ]
        pool = TilePool.from_tiles(tiles, backend=name, device=cfg.device)
        env_cfg = default_config(num_envs=cfg.envs, camera=Intrinsics(width=cfg.width, height=cfg.height))
        env = NavEnv(env_cfg, pool, device=cfg.device, seed=cfg.seed, cuda_graphs=cfg.cuda_graphs)
        env.reset()
        gen = torch.Generator(device=env.device).manual_seed(cfg.seed)

        steps = functools.partial(random_steps, env, gen, cfg.steps)
        tm = measure(steps, device=cfg.device, warmup=1, repeats=cfg.repeats)
        rows.append(
            {
                "backend": name,
                "envs": cfg.envs,
                "pixels": cfg.width * cfg.height,
                "cuda_graphs": cfg.cuda_graphs,
                "ms_per_step": tm.median_ms / cfg.steps,
                "env_steps_per_s": cfg.envs * cfg.steps / tm.median_ms * 1e3,
            }
        )
        progress.update(1)
    return rows


def check(cfg: EnvBench, argv: list[str] | None, prog: str) -> EnvBench:
    """``--cuda-graphs`` needs a CUDA ``--device`` and backends whose kernels a graph captures."""
    return check_cuda_graphs(cfg)


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("env", rows)


CONFIG = EnvBench
"""This case's options (the ``leap-bench env`` flags)."""
