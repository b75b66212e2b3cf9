"""Measurements for docs/backend-warp.md (not a test): ``python tests/backends/warp/bench_warp.py``.

Times the Warp backend on Warp's CPU device (or CUDA with ``--device cuda``) for the sizes of the
task: one 64-env × 200 × 116 raycast on a 640 × 400 tile, for several coarse block sizes B; an
eikonal solve at 160 × 100 and 640 × 400; a belief update (and view) at 1024 environments.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from leap import constants as C
from leap.api import get_backend
from leap.backends.warp import raycast as wr
from leap.camera import D435


def bench_tile(
    rng: np.random.Generator, h: int = 400, w: int = 640, r: float = C.TILE_RESOLUTION
) -> np.ndarray:
    """A synthetic 16 m × 10 m tile: jittered ground, platforms, pits and a pillar field [m]."""
    z = rng.normal(0.0, 0.01, (h, w)).astype(np.float32)
    ys, xs = np.mgrid[0:h, 0:w] * r
    for _ in range(6):  # platforms
        cx, cy, sx, sy = rng.uniform(0, 16), rng.uniform(0, 10), rng.uniform(0.5, 3), rng.uniform(0.5, 3)
        z[(abs(xs - cx) < sx / 2) & (abs(ys - cy) < sy / 2)] += rng.uniform(0.2, 0.6)
    for _ in range(6):  # pits
        cx, cy, sx, sy = rng.uniform(0, 16), rng.uniform(0, 10), rng.uniform(0.3, 2), rng.uniform(0.3, 2)
        z[(abs(xs - cx) < sx / 2) & (abs(ys - cy) < sy / 2)] = -1.0
    for _ in range(60):  # pillars in the right third
        cx, cy, s = rng.uniform(11, 16), rng.uniform(0, 10), rng.uniform(0.1, 0.3)
        z[(abs(xs - cx) < s) & (abs(ys - cy) < s)] = 1.5
    return z


def cameras(rng: np.random.Generator, heights: np.ndarray, n: int, r: float = C.TILE_RESOLUTION):
    """Camera origins 0.7 m above the ground (body 0.3 m + camera 0.4 m), random pan, tilt in [−60°, 0°]."""
    h, w = heights.shape
    ix, iy = rng.integers(20, w - 20, n), rng.integers(20, h - 20, n)
    origins = np.stack([(ix + 0.5) * r, (iy + 0.5) * r, np.maximum(heights[iy, ix], 0.0) + 0.7], 1)
    yaw, tilt = rng.uniform(-np.pi, np.pi, n), rng.uniform(-C.TILT_LIMIT, 0.0, n)
    cy, sy, ct, st = np.cos(yaw), np.sin(yaw), np.cos(-tilt), np.sin(-tilt)
    rz = np.stack(
        [
            np.stack([cy, -sy, 0 * cy], -1),
            np.stack([sy, cy, 0 * cy], -1),
            np.stack([0 * cy, 0 * cy, 1 + 0 * cy], -1),
        ],
        1,
    )
    ry = np.stack(
        [
            np.stack([ct, 0 * ct, st], -1),
            np.stack([0 * ct, 1 + 0 * ct, 0 * ct], -1),
            np.stack([-st, 0 * ct, ct], -1),
        ],
        1,
    )  # pitch down by −tilt about y
    rot = np.einsum("nij,njk->nik", rz, ry)
    goals = np.concatenate(
        [origins[:, :2] + rng.uniform(-3, 3, (n, 2)), np.full((n, 1), 1.0), np.full((n, 1), C.GOAL_RADIUS)], 1
    )
    return origins.astype(np.float32), rot.astype(np.float32), goals.astype(np.float32)


def timed(fn, repeat: int) -> float:
    fn()  # warm-up (compiles on first launch)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cpu", help="'cpu' (NumPy inputs) or 'cuda' (torch CUDA tensors)")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mipmaps", default="1x1,8x1,4x4", help="B x R pairs to time")
    ap.add_argument("--skip-eikonal", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    be = get_backend("warp")
    cuda = args.device == "cuda"
    if cuda:
        import torch

    def conv(a):
        """NumPy input, or a CUDA tensor of it with --device cuda."""
        return torch.from_numpy(np.ascontiguousarray(a)).cuda() if cuda else a

    def sync():
        if cuda:
            torch.cuda.synchronize()

    heights = bench_tile(rng)
    origins, rot, goals = cameras(rng, heights, args.envs)
    dirs = D435.directions()
    tile = np.zeros(args.envs, np.int32)
    h_in = conv(heights[None])
    ins = [conv(x) for x in (tile, origins, rot, dirs, goals)]
    ref = None
    for b, r in (tuple(int(v) for v in s.split("x")) for s in args.mipmaps.split(",")):
        acc = wr.build_accel(h_in, block=b, ratio=r)
        out = wr.raycast(acc, C.TILE_RESOLUTION, *ins, C.CAMERA_MAX_RANGE)

        def run(acc=acc, out=out):
            wr.raycast(acc, C.TILE_RESOLUTION, *ins, C.CAMERA_MAX_RANGE, out=out)
            sync()

        t = timed(run, args.repeat)
        its = wp.zeros(
            (args.envs, dirs.shape[0]), dtype=wp.int32, device=acc["coarse"].device
        )  # instrumentation
        wr.raycast(acc, C.TILE_RESOLUTION, *ins, C.CAMERA_MAX_RANGE, iterations=its)
        its = its.numpy()
        rng_np = np.asarray(out[0].cpu() if hasattr(out[0], "cpu") else out[0])
        same = "" if ref is None else f", identical to the first: {np.array_equal(rng_np, ref)}"
        ref = rng_np if ref is None else ref
        print(
            f"raycast {args.envs} envs x {dirs.shape[0]} rays, B={b:2d} R={r}: {t * 1e3:8.1f} ms, iterations/ray "
            f"mean {its.mean():.1f} p99 {np.percentile(its, 99):.0f} max {its.max()}; "
            f"({args.envs * dirs.shape[0] / t / 1e6:.2f} Mrays/s; hit fraction {np.isfinite(rng_np).mean():.3f}{same})"
        )

    if not args.skip_eikonal:
        for r, (hh, ww) in ((0.1, (100, 160)), (0.025, (400, 640))):
            ys, xs = np.mgrid[0:hh, 0:ww]
            cost = np.ones((1, hh, ww), np.float32)
            cost[0, (xs > ww // 3) & (xs < ww // 3 + 3) & (ys < 0.8 * hh)] = np.inf  # a wall to walk around
            cost[0, (xs > 2 * ww // 3) & (xs < 2 * ww // 3 + 3) & (ys > 0.2 * hh)] = np.inf
            slope = np.zeros((1, hh, ww, 2), np.float32)
            slope[0, ..., 0] = np.sqrt(C.W_H) * 0.3
            goal = np.zeros((1, hh, ww), bool)
            goal[0, hh // 2, ww - 5] = True
            args_e = [conv(x) for x in (cost, slope, goal)]
            t0 = time.perf_counter()
            res = be.eikonal_solve(*args_e, resolution=r)
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = be.eikonal_solve(*args_e, resolution=r)
            sync()
            t = time.perf_counter() - t0
            print(
                f"eikonal {ww} x {hh}: {t:.3f} s (first call incl. compile {first:.3f} s), "
                f"{int(res.sweeps[0])} sweeps, residual {res.residual[0]:.2e}"
            )

    n = 1024
    for scale in (C.FINE, C.COARSE):
        p = dirs.shape[0]
        xy = rng.uniform(2, 8, (n, 2)).astype(np.float32)
        pts = np.concatenate([xy[:, None] + rng.normal(0, 1.5, (n, p, 2)), rng.normal(0, 0.2, (n, p, 1))], 2)
        pts = pts.astype(np.float32)
        mask = rng.random((n, p)) < 0.7
        gp = pts[:, :16].copy()
        gm = mask[:, :16].copy()
        like = conv(xy)
        st = be.belief_init(n, scale, like=like)
        xy_in, pts_in, mask_in, gp_in, gm_in = (conv(a) for a in (xy, pts, mask, gp, gm))
        be.belief_reset(st, conv(np.ones(n, bool)), xy_in)

        def upd(st=st, xy_in=xy_in, pts_in=pts_in, mask_in=mask_in, gp_in=gp_in, gm_in=gm_in):
            be.belief_update(
                st, agent_xy=xy_in, points=pts_in, point_mask=mask_in, goal_points=gp_in, goal_mask=gm_in
            )
            sync()

        yaw, fz = conv(np.zeros(n, np.float32)), conv(np.zeros(n, np.float32))
        vout = be.belief_view(st, agent_xy=xy_in, yaw=yaw, foot_z=fz)

        def view(st=st, xy_in=xy_in, yaw=yaw, fz=fz, vout=vout):
            be.belief_view(st, agent_xy=xy_in, yaw=yaw, foot_z=fz, out=vout)
            sync()

        print(
            f"belief {scale.resolution} m, {n} envs x {p} points: update {timed(upd, args.repeat) * 1e3:.1f} ms, "
            f"view {timed(view, args.repeat) * 1e3:.1f} ms"
        )


if __name__ == "__main__":
    main()
