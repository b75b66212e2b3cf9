"""Micro-benchmarks: raycast, eikonal and belief update at small sizes, per backend."""

from __future__ import annotations

import numpy as np

from leap import constants as C
from leap._arrays import finite_checks
from leap.camera import Intrinsics


def _terrain(rng, T=2, H=100, W=160):
    h = np.zeros((T, H, W), np.float32)
    for t in range(T):
        for _ in range(30):
            x, y = rng.integers(0, W - 10), rng.integers(0, H - 10)
            h[t, y : y + rng.integers(2, 10), x : x + rng.integers(2, 10)] = rng.uniform(-1, 1)
    return h


def test_raycast(benchmark, backend):
    """16 envs × 80 × 48 rays on 160 × 100 tiles at 0.1 m."""
    rng = np.random.default_rng(0)
    h = _terrain(rng)
    scene = backend.scene(h, resolution=0.1)
    n = 16
    dirs = Intrinsics(width=80, height=48).directions()
    tile = (np.arange(n) % 2).astype(np.int64)
    origins = np.stack([rng.uniform(1, 15, n), rng.uniform(1, 9, n), np.full(n, 1.5)], -1).astype(np.float32)
    rot = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
    goals = np.zeros((n, 4), np.float32)
    with finite_checks(False):
        benchmark(backend.raycast, scene, tile, origins, rot, dirs, goals)


def test_eikonal(benchmark, backend):
    """One 160 × 100 flat tile with a wall, goal in a corner."""
    cost = np.ones((1, 100, 160), np.float32)
    cost[0, 20:80, 70:75] = np.inf
    slope = np.zeros((1, 100, 160, 2), np.float32)
    goal = np.zeros((1, 100, 160), bool)
    goal[0, 5, 5] = True
    benchmark.pedantic(backend.eikonal, args=(cost, slope, goal), kwargs={"resolution": 0.1}, rounds=3)


def test_belief_update(benchmark, backend):
    """256 envs × 4096 points, fine scale: update + view."""
    rng = np.random.default_rng(0)
    n, p = 256, 4096
    agent = rng.uniform(2, 14, (n, 2)).astype(np.float32)
    pts = np.concatenate(
        [agent[:, None] + rng.uniform(-2, 2, (n, p, 2)), rng.uniform(0, 1, (n, p, 1))], -1
    ).astype(np.float32)
    mask = np.ones((n, p), bool)
    state = backend.belief_init(n, C.FINE)
    backend.belief_reset(state, np.ones(n, bool), agent)
    yaw = np.zeros(n, np.float32)

    def step():
        backend.belief_update(
            state, agent_xy=agent, points=pts, point_mask=mask, goal_points=pts[:, :8], goal_mask=mask[:, :8]
        )
        backend.belief_view(state, agent_xy=agent, yaw=yaw, foot_z=yaw)

    with finite_checks(False):
        benchmark(step)
