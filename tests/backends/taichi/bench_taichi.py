"""Measurements for docs/backend-taichi.md (not a test): ``python tests/backends/taichi/bench_taichi.py``.

Times the Taichi backend on the CPU arch (``LEAP_TAICHI_ARCH=cuda`` and CUDA tensors for a GPU)
at the task's sizes: one 64-env × 200 × 116 raycast on 640 × 400 tiles of two families for every
acceleration configuration; an eikonal solve at 160 × 100 and 640 × 400; a belief update and
view at 1024 environments. Each number is the minimum over ``--repeats`` warm runs (compilation
excluded), wall clock and process CPU time (on a shared machine CPU time is the steadier one).
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np

from leap import constants as C
from leap.backends.taichi import RaycastAccel, TaichiBackend
from leap.backends.taichi import raycast as taichi_raycast
from leap.camera import D435
from leap.terrain import cost as tcost
from leap.terrain.families import generate

CONFIGS = {
    "none": RaycastAccel(mip_blocks=()),
    "coarse B=8": RaycastAccel(mip_blocks=(8,)),
    "coarse B=16": RaycastAccel(mip_blocks=(16,)),
    "coarse B=32": RaycastAccel(mip_blocks=(32,)),
    "mipmap 8,32": RaycastAccel(mip_blocks=(8, 32)),
    "mipmap 4,16,64": RaycastAccel(mip_blocks=(4, 16, 64)),
    "mipmap 8,32,128": RaycastAccel(mip_blocks=(8, 32, 128)),
    "DT K=8": RaycastAccel(mip_blocks=(), dt_levels=8),
    "DT K=4": RaycastAccel(mip_blocks=(), dt_levels=4),
    "DT K=8 + coarse B=16": RaycastAccel(mip_blocks=(16,), dt_levels=8),
    "DT K=8 + mipmap 8,32": RaycastAccel(mip_blocks=(8, 32), dt_levels=8),
}


def timed(fn, repeats: int) -> tuple[float, float]:
    """(min wall [s], min process CPU [s]) over ``repeats`` calls after one warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def cameras(rng: np.random.Generator, heights: np.ndarray, n: int, r: float):
    """Camera poses 0.7 m above the ground (body 0.3 m + camera 0.4 m), any yaw, tilt in [−60°, 0°]."""
    h, w = heights.shape
    ix, iy = rng.integers(20, w - 20, n), rng.integers(20, h - 20, n)
    origins = np.stack([(ix + 0.5) * r, (iy + 0.5) * r, heights[iy, ix] + 0.7], 1).astype(np.float32)
    yaw, pitch = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, C.TILT_LIMIT, n)  # pitch > 0: down
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rot = np.zeros((n, 3, 3))
    rot[:, 0] = np.stack([cy * cp, -sy, cy * sp], 1)
    rot[:, 1] = np.stack([sy * cp, cy, sy * sp], 1)
    rot[:, 2] = np.stack([-sp, 0 * sp, cp], 1)
    goals = np.concatenate(
        [origins[:, :2] + rng.uniform(-3, 3, (n, 2)), origins[:, 2:] + 0.5, np.full((n, 1), C.GOAL_RADIUS)], 1
    ).astype(np.float32)
    return origins, rot.astype(np.float32), goals


def bench_raycast(repeats: int, n_env: int) -> None:
    dirs = D435.directions()
    rng = np.random.default_rng(0)
    for family in ("pillars", "islands"):
        tile = generate(family, 0)
        h = np.ascontiguousarray(tile.heights, np.float32)[None]
        origins, rot, goals = cameras(rng, h[0], n_env, tile.resolution)
        idx = np.zeros(n_env, np.int32)
        reference = None
        print(f"raycast {family} {h.shape[2]}x{h.shape[1]}, {n_env} envs x {dirs.shape[0]} rays")
        for name, cfg in CONFIGS.items():
            b = TaichiBackend(accel=cfg)
            t0 = time.perf_counter()
            scene = b.scene(h, resolution=tile.resolution)
            build = time.perf_counter() - t0
            ranges = b.raycast(scene, idx, origins, rot, dirs, goals)[0]
            steps = np.zeros(ranges.shape, np.int32)
            taichi_raycast.raycast(
                scene, idx, origins, rot, dirs, goals, C.CAMERA_MAX_RANGE, None, steps=steps
            )
            if reference is None:
                reference = ranges
            assert np.array_equal(np.isinf(ranges), np.isinf(reference))
            wall, cpu = timed(functools.partial(b.raycast, scene, idx, origins, rot, dirs, goals), repeats)
            print(
                f"  {name:22s} build {build * 1e3:7.1f} ms   raycast wall {wall * 1e3:7.1f} ms"
                f"   cpu {cpu * 1e3:7.1f} ms   iterations/ray mean {steps.mean():6.1f} p99 "
                f"{np.percentile(steps, 99):5.0f}   hits {np.isfinite(ranges).mean():.2f}",
                flush=True,
            )


def bench_eikonal(repeats: int) -> None:
    b = TaichiBackend()
    for family, r in (("pillars", 0.1), ("islands", 0.1), ("pillars", C.TILE_RESOLUTION)):
        tile = generate(family, 0, resolution=r)
        feasible = tcost.feasible_mask(tile.heights, resolution=r)
        cost, slope = tcost.cost_fields(tile.heights, feasible, resolution=r)
        goal = tcost.goal_mask_for(cost.shape, tile.goal_xy, resolution=r)
        args = (cost[None], slope[None], goal[None])
        res = b.eikonal_solve(*args, resolution=r)
        wall, cpu = timed(lambda a=args, r=r: b.eikonal_solve(*a, resolution=r), repeats if r > 0.05 else 1)
        print(
            f"eikonal {family} {cost.shape[1]}x{cost.shape[0]}: {int(res.sweeps[0])} sweeps, residual "
            f"{float(res.residual[0]):.1e}; wall {wall:.3f} s, cpu {cpu:.3f} s",
            flush=True,
        )


def bench_belief(repeats: int, n_env: int, n_points: int) -> None:
    rng = np.random.default_rng(0)
    b = TaichiBackend()
    for scale in (C.FINE, C.COARSE):
        state = b.belief_init(n_env, scale)
        xy = rng.uniform(2, 14, (n_env, 2)).astype(np.float32)
        b.belief_reset(state, np.ones(n_env, bool), xy)
        pts = np.concatenate(
            [
                xy[:, None] + rng.normal(0, 1.0, (n_env, n_points, 2)),
                rng.normal(0, 0.2, (n_env, n_points, 1)),
            ],
            -1,
        ).astype(np.float32)
        pm = rng.random((n_env, n_points)) < 0.8
        gp, gm = pts[:, :256].copy(), rng.random((n_env, 256)) < 0.05

        step = functools.partial(
            b.belief_update, state, agent_xy=xy, points=pts, point_mask=pm, goal_points=gp, goal_mask=gm
        )
        wall, cpu = timed(step, repeats)
        zeros = np.zeros(n_env, np.float32)
        out = np.empty((n_env, 5, scale.view, scale.view), np.float32)
        vwall, vcpu = timed(
            functools.partial(b.belief_view, state, agent_xy=xy, yaw=zeros, foot_z=zeros, out=out), repeats
        )
        print(
            f"belief r={scale.resolution} {n_env} envs x {n_points} points: update wall {wall * 1e3:.1f} ms "
            f"(cpu {cpu * 1e3:.1f}), view wall {vwall * 1e3:.1f} ms (cpu {vcpu * 1e3:.1f})",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--belief-envs", type=int, default=1024)
    parser.add_argument("--belief-points", type=int, default=D435.num_rays)
    parser.add_argument("--only", choices=("raycast", "eikonal", "belief"), default=None)
    args = parser.parse_args()
    if args.only in (None, "raycast"):
        bench_raycast(args.repeats, args.envs)
    if args.only in (None, "eikonal"):
        bench_eikonal(args.repeats)
    if args.only in (None, "belief"):
        bench_belief(args.repeats, args.belief_envs, args.belief_points)


if __name__ == "__main__":
    main()
