"""``leap-bench accel``: the raycast per acceleration configuration of the taichi and warp backends.

For each terrain family (one tile, seed 0) and each configuration: the time to build the scene's
acceleration maps, ms per depth pass (median and IQR), rays/s, the traversal iterations per ray (mean,
p99: the deterministic work measure behind each backend's default, docs/backend-taichi.md and
docs/backend-warp.md), the hit fraction, and the agreement with the backend's first configuration
(the same rays hit; the largest range difference). Taichi configurations are named
(:data:`TAICHI_ACCELS`: coarse max grids of block B, mip pyramids, the occupancy distance transform of
K levels); warp's are ``BxR`` (coarse block B cells, group ratio R).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from leap import cli_checks as cc
from leap import constants as C
from leap.bench.common import Common, NoProgress, backend_inputs
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure, synchronize

TAICHI_ACCELS = {
    "none": ((), 0),
    "coarse8": ((8,), 0),
    "coarse16": ((16,), 0),
    "coarse32": ((32,), 0),
    "mip8-32": ((8, 32), 0),
    "mip4-16-64": ((4, 16, 64), 0),
    "mip8-32-128": ((8, 32, 128), 0),
    "dt8": ((), 8),
    "dt4": ((), 4),
    "dt8+coarse16": ((16,), 8),
    "dt8+mip8-32": ((8, 32), 8),
}
"""Taichi acceleration configurations by name: (``RaycastAccel.mip_blocks``, ``dt_levels``)."""

TaichiAccel = Literal[tuple(TAICHI_ACCELS)]  # type: ignore[valid-type]


@dataclass(frozen=True, kw_only=True)
class AccelBench(Common):
    """Depth passes per acceleration configuration of the taichi and warp backends."""

    envs: int = 64
    """Environments (one camera each)."""
    width: int = C.CAMERA_WIDTH
    """Image width [px]."""
    height: int = C.CAMERA_HEIGHT
    """Image height [px]."""
    families: tuple[str, ...] = ("pillars", "islands")
    """Terrain families (one tile each, seed 0)."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m]."""
    taichi: tuple[TaichiAccel, ...] = tuple(TAICHI_ACCELS)
    """Taichi configurations (names of TAICHI_ACCELS)."""
    warp: tuple[str, ...] = ("1x1", "8x1", "4x4")
    """Warp configurations: BxR, coarse block B [cells] and group ratio R."""


def _warp_blocks(specs: tuple[str, ...]) -> list[tuple[int, int]]:
    out = []
    for s in specs:
        try:
            b, r = (int(v) for v in s.lower().split("x"))
        except ValueError:
            raise cc.CLIError(f"--warp {s}: not BxR (e.g. 4x4)") from None
        out.append((b, r))
    return out


def check(cfg: AccelBench, argv: list[str] | None, prog: str) -> AccelBench:
    """Only taichi and warp have acceleration maps; warp's configurations must read BxR."""
    other = [b for b in cfg.backends if b not in ("taichi", "warp")]
    if other:
        raise cc.CLIError(f"--backends {' '.join(other)}: only taichi and warp have acceleration maps")
    _warp_blocks(cfg.warp)
    return cfg


def _configs(cfg: AccelBench, name: str, heights, inputs):
    """(config name, build() → scene, call(scene, out=None, iterations=None) → (ranges, hit), counter)."""
    if name == "taichi":
        from leap.backends.taichi import RaycastAccel, TaichiBackend
        from leap.backends.taichi import raycast as tr

        for key in cfg.taichi:
            blocks, levels = TAICHI_ACCELS[key]
            be = TaichiBackend(accel=RaycastAccel(mip_blocks=blocks, dt_levels=levels))

            def call(scene, out=None, iterations=None, be=be):
                if iterations is not None:
                    return tr.raycast(scene, *inputs, C.CAMERA_MAX_RANGE, None, steps=iterations)
                return be.raycast(scene, *inputs, max_range=C.CAMERA_MAX_RANGE, out=out)

            yield key, functools.partial(be.scene, heights, resolution=cfg.resolution), call
    else:
        from leap.backends.warp import raycast as wr

        for b, r in _warp_blocks(cfg.warp):

            def call(acc, out=None, iterations=None):
                return wr.raycast(
                    acc, cfg.resolution, *inputs, C.CAMERA_MAX_RANGE, out=out, iterations=iterations
                )

            yield f"{b}x{r}", functools.partial(wr.build_accel, heights, block=b, ratio=r), call


def _counter(name: str, like, shape):
    """An (N, P) int32 iteration counter of the kind the backend's kernel writes."""
    if name == "warp":
        import warp as wp

        from leap.backends.warp import runtime

        return wp.zeros(shape, dtype=wp.int32, device=runtime.device_of(like))
    if type(like).__module__.startswith("torch"):
        import torch

        return torch.zeros(shape, dtype=torch.int32, device=like.device)
    return np.zeros(shape, np.int32)


def run(cfg: AccelBench, progress=None) -> list[dict]:
    """A row per (family, backend, configuration)."""
    from leap import get_backend
    from leap._arrays import finite_checks, to_numpy
    from leap.bench.scenes import camera_poses
    from leap.camera import Intrinsics
    from leap.terrain.families import generate

    progress = NoProgress() if progress is None else progress
    rng = np.random.default_rng(cfg.seed)
    dirs = Intrinsics(width=cfg.width, height=cfg.height).directions()
    rows = []
    for family in cfg.families:
        heights = generate(family, 0, resolution=cfg.resolution).heights[None].astype(np.float32)
        tile, origins, rot = camera_poses(heights, cfg.resolution, cfg.envs, rng=rng)
        goals = np.concatenate(
            [origins[:, :2] + rng.uniform(-3, 3, (cfg.envs, 2)), origins[:, 2:] + 0.5],
            1,
        )
        goals = np.concatenate([goals, np.full((cfg.envs, 1), C.GOAL_RADIUS)], 1).astype(np.float32)
        rays = cfg.envs * len(dirs)
        for name in cfg.backends:
            h_in, *inputs = backend_inputs(
                get_backend(name), cfg.device, heights, tile, origins, rot, dirs, goals
            )
            first = None
            for key, build, call in _configs(cfg, name, h_in, inputs):
                progress.set_description(f"accel {family} {name} {key}")
                t0 = time.perf_counter()
                scene = build()
                synchronize(cfg.device)
                build_ms = (time.perf_counter() - t0) * 1e3
                with finite_checks(False):
                    out = call(scene)
                    tm = measure(
                        functools.partial(call, scene, out=out),
                        device=cfg.device,
                        warmup=cfg.warmup,
                        repeats=cfg.repeats,
                    )
                    counts = _counter(name, inputs[1], (cfg.envs, len(dirs)))
                    call(scene, iterations=counts)
                ranges, its = to_numpy(out[0]), to_numpy(counts.numpy() if name == "warp" else counts)
                first = ranges if first is None else first
                fin = np.isfinite(ranges) & np.isfinite(first)
                rows.append(
                    {
                        "family": family,
                        "backend": name,
                        "accel": key,
                        "rays": rays,
                        "build_ms": build_ms,
                        "ms": tm.median_ms,
                        "iqr_ms": tm.spread_ms,
                        "grays_per_s": rays / tm.median_ms / 1e6,
                        "iterations_mean": float(its.mean()),
                        "iterations_p99": float(np.percentile(its, 99)),
                        "hit_fraction": float(np.isfinite(ranges).mean()),
                        "same_hits_as_first": bool(np.array_equal(np.isinf(ranges), np.isinf(first))),
                        "max_diff_to_first_m": float(np.abs(ranges[fin] - first[fin]).max(initial=0.0)),
                    }
                )
                progress.update(1)
    return rows


def progress_total(cfg: AccelBench) -> int:
    per = {"taichi": len(cfg.taichi), "warp": len(cfg.warp)}
    return len(cfg.families) * sum(per.get(b, 0) for b in cfg.backends)


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("accel", rows)


CONFIG = AccelBench
"""This case's options (the ``leap-bench accel`` flags)."""
