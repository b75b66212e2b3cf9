"""Measure NavEnv steps per second: ``python -m leap.learn.env.bench --backend numpy --num-envs 16``.

The tiles are synthetic full-size (16 m × 10 m at 0.025 m) pillar fields, so the measurement needs
no terrain cache; their φ is the straight-line distance to the goal on feasible cells — a
stand-in with the right dtype, shape and +inf pattern (the step's cost does not depend on φ's
values). Prints one line per configuration; reports environment steps/s (N × control steps / s).
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np
import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.env.config import cpu_test_config
from leap.learn.env.env import NavEnv
from leap.learn.env.tiles import TilePool

__all__ = ["measure", "synthetic_tile"]


def synthetic_tile(seed: int, *, resolution: float = C.TILE_RESOLUTION) -> SimpleNamespace:
    """A solved-tile look-alike: flat ground with 40 random 0.4 m × 0.4 m × 1 m pillars."""
    from leap.terrain.cost import feasible_mask

    rng = np.random.default_rng(seed)
    w, h = round(C.TILE_SIZE_X / resolution), round(C.TILE_SIZE_Y / resolution)
    heights = rng.uniform(0.0, 0.02, (h, w)).astype(np.float32)
    xs, ys = (np.arange(n) * resolution + resolution / 2 for n in (w, h))
    for cx, cy in rng.uniform((3.0, 1.0), (13.0, 9.0), (40, 2)):
        m = (abs(xs[None, :] - cx) < 0.2) & (abs(ys[:, None] - cy) < 0.2)
        heights[m] = 1.0
    feasible = feasible_mask(heights, resolution=resolution)
    goal, start = np.array([15.0, 5.0]), np.array([1.0, 5.0])
    dist = np.hypot(xs[None, :] - goal[0], ys[:, None] - goal[1]).astype(np.float32)
    phi = np.where(feasible, dist, np.inf).astype(np.float32)
    pts = np.linspace(start, goal, 141).astype(np.float32)
    arc = np.linspace(0.0, 14.0, 141).astype(np.float32)
    tile = SimpleNamespace(family="pillars", seed=seed, resolution=resolution, heights=heights, goal_xy=goal)
    return SimpleNamespace(
        tile=tile,
        feasible=feasible,
        phi=phi,
        chain=SimpleNamespace(points=pts, arclength=arc),
        phi_spawn=float(np.hypot(*(start - goal))),
    )


def measure(
    *,
    backend: str,
    num_envs: int,
    steps: int,
    width: int,
    height: int,
    device: str = "cpu",
    tiles: int = 2,
    seed: int = 0,
) -> float:
    """Environment steps per second of NavEnv under random actions (after 3 warm-up steps)."""
    pool = TilePool.from_tiles(
        [synthetic_tile(seed + k) for k in range(tiles)], backend=backend, device=device
    )
    cfg = cpu_test_config(num_envs=num_envs, camera=Intrinsics(width=width, height=height))
    env = NavEnv(cfg, pool, device=device, seed=seed)
    env.reset()
    g = torch.Generator(device=device).manual_seed(seed)
    acts = [torch.randn(num_envs, 4, generator=g, device=device) for _ in range(steps + 3)]
    for a in acts[:3]:
        env.step(a)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for a in acts[3:]:
        env.step(a)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return num_envs * steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backend", default="numpy")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16])
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--image", default="40x24", help="WxH, e.g. 40x24 or 200x116")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0 = leave)")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    w, h = (int(v) for v in a.image.lower().split("x"))
    for n in a.num_envs:
        sps = measure(backend=a.backend, num_envs=n, steps=a.steps, width=w, height=h, device=a.device)
        print(
            f"backend={a.backend} device={a.device} num_envs={n} image={w}x{h} threads={torch.get_num_threads()}: "
            f"{sps:,.0f} env-steps/s ({sps / n:.1f} control steps/s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
