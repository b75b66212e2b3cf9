"""CUDA checks of the Taichi backend, run in a fresh process by ``test_taichi_cuda.py`` (needs a GPU).

Taichi has one arch per process, so this script makes its *first* Taichi call with CUDA tensors
(→ ``ti.cuda``) and compares every operation with the NumPy reference backend, which does not use
Taichi. It also checks that outputs stay on the input's device and that ``out=`` buffers on the
device are written in place. Exit status 0 = all checks passed. ``--bench`` adds GPU timings.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

import leap
from leap import constants as C
from leap.backends.taichi import runtime
from leap.camera import D435


def check_raycast(tb, nb, rng, dev) -> None:
    h = rng.uniform(0.0, 0.5, (2, 60, 90)).astype(np.float32)
    h[:, 20:30, 10:80] += 1.5
    h[1, 40:50, 20:60] = -1.0
    n, dirs = 16, D435.directions()[::7]
    origins = np.stack([rng.uniform(0, 9, n), rng.uniform(0, 6, n), rng.uniform(0.6, 2.5, n)], 1).astype(
        np.float32
    )
    yaw = rng.uniform(-np.pi, np.pi, n)
    rot = np.zeros((n, 3, 3), np.float32)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
        1.0,
    )
    goals = np.concatenate([origins[:, :2] + 1.0, origins[:, 2:], np.full((n, 1), 0.5)], 1).astype(np.float32)
    tile = (np.arange(n) % 2).astype(np.int64)
    want_t, want_g = nb.raycast(nb.scene(h, resolution=0.1), tile, origins, rot, dirs, goals)
    cuda = [torch.from_numpy(a).to(dev) for a in (tile, origins, rot, dirs, goals)]
    scene = tb.scene(torch.from_numpy(h).to(dev), resolution=0.1)
    assert runtime.current_arch() == "cuda", runtime.current_arch()
    out = (
        torch.empty((n, dirs.shape[0]), device=dev),
        torch.empty((n, dirs.shape[0]), dtype=torch.bool, device=dev),
    )
    got = tb.raycast(scene, *cuda, out=out)
    assert got[0] is out[0] and got[1] is out[1] and got[0].device == dev
    got_t, got_g = got[0].cpu().numpy(), got[1].cpu().numpy()
    assert np.array_equal(np.isinf(want_t), np.isinf(got_t)), "hit/miss differs"
    fin = np.isfinite(want_t)
    err = np.abs(got_t[fin] - want_t[fin]) / (1 + want_t[fin])
    assert err.max() <= 1e-4, err.max()
    assert np.array_equal(want_g, got_g), "goal bits differ"
    print(f"raycast ok: {fin.sum()} hits, max rel err {err.max():.2e}, {want_g.sum()} goal bits")


def check_eikonal(tb, nb, rng, dev) -> None:
    t, h, w = 3, 40, 60
    cost = (1 + rng.random((t, h, w)) * 2).astype(np.float32)
    cost[0, 5:35, 30] = np.inf
    slope = (rng.normal(size=(t, h, w, 2)) * 0.5).astype(np.float32)
    goal = np.zeros((t, h, w), bool)
    goal[0, 20, 2] = goal[1, 0, 0] = goal[2, 39, 59] = True
    want = nb.eikonal_solve(cost, slope, goal, resolution=0.1)
    got = tb.eikonal_solve(*(torch.from_numpy(a).to(dev) for a in (cost, slope, goal)), resolution=0.1)
    assert got.phi.device == dev
    phi = got.phi.cpu().numpy()
    assert got.sweeps.tolist() == want.sweeps.tolist(), (got.sweeps, want.sweeps)
    assert np.array_equal(np.isinf(phi), np.isinf(want.phi))
    fin = np.isfinite(want.phi)
    np.testing.assert_allclose(phi[fin], want.phi[fin], rtol=2e-6, atol=1e-6)
    print(f"eikonal ok: sweeps {got.sweeps.tolist()}")


def check_belief(tb, nb, rng, dev) -> None:
    for scale in (C.FINE, C.COARSE):
        n, p, q = 8, 500, 40
        xy = rng.uniform(1, 5, (n, 2)).astype(np.float32)
        ref = nb.belief_init(n, scale)
        st = tb.belief_init(n, scale, like=torch.zeros(1, device=dev))
        nb.belief_reset(ref, np.ones(n, bool), xy)
        tb.belief_reset(st, torch.ones(n, dtype=torch.bool, device=dev), torch.from_numpy(xy).to(dev))
        for _ in range(4):
            xy = (xy + rng.normal(0, 3 * scale.resolution, (n, 2))).astype(np.float32)
            pts = np.concatenate(
                [
                    xy[:, None] + rng.normal(0, 10 * scale.resolution, (n, p, 2)),
                    rng.normal(0.3, 0.4, (n, p, 1)),
                ],
                -1,
            ).astype(np.float32)
            pm = rng.random((n, p)) < 0.8
            gp, gm = pts[:, :q].copy(), rng.random((n, q)) < 0.5
            nb.belief_update(ref, agent_xy=xy, points=pts, point_mask=pm, goal_points=gp, goal_mask=gm)
            args = {
                k: torch.from_numpy(v).to(dev)
                for k, v in dict(agent_xy=xy, points=pts, point_mask=pm, goal_points=gp, goal_mask=gm).items()
            }
            tb.belief_update(st, **args)
            assert np.array_equal(ref.origin, st.origin.cpu().numpy())
            diff = np.abs(ref.stats - st.stats.cpu().numpy()).max()
            assert diff <= 1e-5, diff  # f64 atomics: summation order may differ from the reference
        yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
        foot = rng.normal(0, 0.3, n).astype(np.float32)
        want = nb.belief_view(ref, agent_xy=xy, yaw=yaw, foot_z=foot)
        out = torch.empty((n, 5, scale.view, scale.view), device=dev)
        got = tb.belief_view(
            st,
            agent_xy=torch.from_numpy(xy).to(dev),
            yaw=torch.from_numpy(yaw).to(dev),
            foot_z=torch.from_numpy(foot).to(dev),
            out=out,
        )
        assert got is out
        np.testing.assert_allclose(got.cpu().numpy(), want, rtol=1e-5, atol=1e-5)
    print("belief ok")


def bench(tb, dev) -> None:
    from leap.terrain import cost as tcost
    from leap.terrain.families import generate

    def timed(fn, reps=5):
        fn()
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        torch.cuda.synchronize()
        return (time.perf_counter() - t0) / reps

    rng = np.random.default_rng(0)
    tile = generate("pillars", 0)
    h = torch.from_numpy(np.ascontiguousarray(tile.heights)[None]).to(dev)
    scene = tb.scene(h, resolution=tile.resolution)
    n = 64
    ix, iy = rng.integers(20, 620, n), rng.integers(20, 380, n)
    org = np.stack([(ix + 0.5) * 0.025, (iy + 0.5) * 0.025, tile.heights[iy, ix] + 0.7], 1).astype(np.float32)
    rot = np.tile(np.array([[0.8, 0, 0.6], [0, 1, 0], [-0.6, 0, 0.8]], np.float32), (n, 1, 1))
    args = [
        torch.from_numpy(a).to(dev)
        for a in (np.zeros(n, np.int32), org, rot, D435.directions(), np.zeros((n, 4), np.float32))
    ]
    print(f"bench raycast 64 x 23200 on 640x400: {timed(lambda: tb.raycast(scene, *args)) * 1e3:.2f} ms")
    for r in (0.1, 0.025):
        t = generate("pillars", 0, resolution=r)
        feas = tcost.feasible_mask(t.heights, resolution=r)
        cost, slope = tcost.cost_fields(t.heights, feas, resolution=r)
        goal = tcost.goal_mask_for(cost.shape, t.goal_xy, resolution=r)
        a = [torch.from_numpy(x[None]).to(dev) for x in (cost, slope, goal)]
        res = tb.eikonal_solve(*a, resolution=r)
        print(
            f"bench eikonal {cost.shape[1]}x{cost.shape[0]}: {int(res.sweeps[0])} sweeps "
            f"{timed(lambda a=a, r=r: tb.eikonal_solve(*a, resolution=r), 2) * 1e3:.1f} ms"
        )
    n, p = 1024, D435.num_rays
    st = tb.belief_init(n, C.FINE, like=h)
    xy = torch.rand((n, 2), device=dev) * 10 + 2
    tb.belief_reset(st, torch.ones(n, dtype=torch.bool, device=dev), xy)
    pts = torch.cat(
        [xy[:, None] + torch.randn((n, p, 2), device=dev), torch.randn((n, p, 1), device=dev) * 0.2], -1
    )
    pm = torch.rand((n, p), device=dev) < 0.8
    gp, gm = pts[:, :256].contiguous(), torch.rand((n, 256), device=dev) < 0.05
    dt = timed(
        lambda: tb.belief_update(st, agent_xy=xy, points=pts, point_mask=pm, goal_points=gp, goal_mask=gm)
    )
    out = torch.empty((n, 5, 32, 32), device=dev)
    z = torch.zeros(n, device=dev)
    dv = timed(lambda: tb.belief_view(st, agent_xy=xy, yaw=z, foot_z=z, out=out))
    print(f"bench belief 1024 envs x {p} points: update {dt * 1e3:.2f} ms, view {dv * 1e3:.2f} ms")


def bench_accel(dev) -> None:
    """GPU time of one 64-env × 200 × 116 raycast per acceleration configuration (two families)."""
    from leap.backends.taichi import RaycastAccel, TaichiBackend
    from leap.terrain.families import generate

    configs = {
        "none": (),
        "coarse 8": (8,),
        "coarse 16": (16,),
        "mipmap 8,32": (8, 32),
        "mipmap 4,16,64": (4, 16, 64),
    }
    rng = np.random.default_rng(0)
    dirs = torch.from_numpy(D435.directions()).to(dev)
    for family in ("pillars", "islands"):
        tile = generate(family, 0)
        heights = np.array(tile.heights, np.float32)
        n = 64
        ix, iy = rng.integers(20, 620, n), rng.integers(20, 380, n)
        org = np.stack([(ix + 0.5) * 0.025, (iy + 0.5) * 0.025, heights[iy, ix] + 0.7], 1).astype(np.float32)
        yaw, pitch = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, C.TILT_LIMIT, n)
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        rot = np.zeros((n, 3, 3), np.float32)
        rot[:, 0] = np.stack([cy * cp, -sy, cy * sp], 1)
        rot[:, 1] = np.stack([sy * cp, cy, sy * sp], 1)
        rot[:, 2] = np.stack([-sp, 0 * sp, cp], 1)
        args = [torch.from_numpy(a).to(dev) for a in (np.zeros(n, np.int32), org, rot)]
        goals = torch.zeros((n, 4), device=dev)
        for name, blocks in [*configs.items(), ("DT K=8", None)]:
            cfg = (
                RaycastAccel(mip_blocks=(), dt_levels=8)
                if blocks is None
                else RaycastAccel(mip_blocks=blocks)
            )
            b = TaichiBackend(accel=cfg)
            scene = b.scene(torch.from_numpy(heights[None]).to(dev), resolution=tile.resolution)
            out = (
                torch.empty((n, dirs.shape[0]), device=dev),
                torch.empty((n, dirs.shape[0]), dtype=torch.bool, device=dev),
            )
            for _ in range(3):
                b.raycast(scene, *args, dirs, goals, out=out)
            torch.cuda.synchronize()
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            for _ in range(20):
                b.raycast(scene, *args, dirs, goals, out=out)
            end.record()
            torch.cuda.synchronize()
            print(
                f"bench-accel {family:8s} {name:16s} {start.elapsed_time(end) / 20:.3f} ms per pass "
                f"(hits {float(torch.isfinite(out[0]).float().mean()):.2f})"
            )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bench", action="store_true")
    parser.add_argument("--bench-accel", action="store_true")
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("no CUDA device")
        return 2
    dev = torch.device("cuda", torch.cuda.current_device())
    tb, nb = leap.get_backend("taichi"), leap.get_backend("numpy")
    rng = np.random.default_rng(7)
    check_raycast(tb, nb, rng, dev)  # first Taichi call: CUDA tensors → ti.cuda
    check_eikonal(tb, nb, rng, dev)
    check_belief(tb, nb, rng, dev)
    # NumPy inputs are still accepted once Taichi runs on CUDA (Taichi copies them).
    r, _ = tb.raycast(
        tb.scene(np.zeros((1, 4, 4), np.float32), resolution=1.0),
        np.zeros(1, np.int32),
        np.array([[1.5, 1.5, 2.0]], np.float32),
        np.eye(3, dtype=np.float32)[None],
        np.array([[0, 0, -1.0]], np.float32),
        np.zeros((1, 4), np.float32),
    )
    assert isinstance(r, np.ndarray) and r[0, 0] == 2.0
    print("numpy-on-cuda ok")
    if args.bench:
        bench(tb, dev)
    if args.bench_accel:
        bench_accel(dev)
    print("ALL CUDA CHECKS PASSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
