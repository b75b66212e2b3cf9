"""Cost-to-go φ on the Taichi backend (§4): hand-computed values, stopping rule, reference agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest


def _flat(h, w, *, cost=1.0):
    return np.full((1, h, w), cost, np.float32), np.zeros((1, h, w, 2), np.float32)


def test_k2_flat_is_octile_distance(tb):
    """K = 2 on flat ground is 8-neighbour Dijkstra: φ = max(|dx|, |dy|) + (√2 − 1)·min(|dx|, |dy|)."""
    cost, slope = _flat(3, 4)
    goal = np.zeros((1, 3, 4), bool)
    goal[0, 1, 1] = True
    phi = tb.eikonal(cost, slope, goal, resolution=1.0, samples=2)
    iy, ix = np.mgrid[0:3, 0:4]
    dx, dy = np.abs(ix - 1), np.abs(iy - 1)
    octile = np.maximum(dx, dy) + (math.sqrt(2) - 1) * np.minimum(dx, dy)
    np.testing.assert_allclose(phi[0], octile, rtol=1e-6)


def test_slope_cost_in_a_corridor(tb):
    """In a one-row corridor with a = 2 and s = (1, 0), each step along x costs r·(a + s_x²) = 0.5·3."""
    cost, slope = _flat(1, 4, cost=2.0)
    slope[..., 0] = 1.0
    goal = np.zeros((1, 1, 4), bool)
    goal[0, 0, 0] = True
    res = tb.eikonal_solve(cost, slope, goal, resolution=0.5)
    np.testing.assert_allclose(res.phi[0, 0], [0.0, 1.5, 3.0, 4.5], rtol=1e-6)
    # The front reaches one new cell per sweep (3 sweeps), the 4th changes nothing: residual 0.
    assert res.sweeps.tolist() == [4] and res.residual.tolist() == [0.0]
    assert res.sweeps.dtype == np.int64 and res.residual.dtype == np.float64


def test_walls_and_unreachable_cells_are_inf(tb):
    """Infeasible cells (cost +inf) and cells cut off from the goal read +inf; a goal on a wall is pinned to 0."""
    cost, slope = _flat(3, 5)
    cost, slope = np.repeat(cost, 2, axis=0), np.repeat(slope, 2, axis=0)
    cost[:, :, 2] = np.inf  # a full-height wall at ix = 2 in both tiles
    goal = np.zeros((2, 3, 5), bool)
    goal[0, 1, 0] = True  # tile 0: goal left of the wall
    goal[1, 0, 2] = True  # tile 1: goal on the wall itself
    phi = tb.eikonal(cost, slope, goal, resolution=1.0, samples=2)
    assert np.isinf(phi[0, :, 2:]).all() and np.isfinite(phi[0, :, :2]).all()
    assert phi[1, 0, 2] == 0.0 and np.isinf(phi[1, 1:, 2]).all()
    assert phi[1, 0, 1] == pytest.approx(1.0) and phi[1, 0, 3] == pytest.approx(1.0)
    assert phi[1, 1, 3] == pytest.approx(math.sqrt(2), rel=1e-6)  # diagonal from the wall goal


def test_sweep_cap_warns_and_reports(tb):
    """Hitting max_sweeps before convergence warns, reports sweeps == cap and the residual (+inf: front moving)."""
    cost, slope = _flat(1, 6)
    goal = np.zeros((1, 1, 6), bool)
    goal[0, 0, 0] = True
    with pytest.warns(RuntimeWarning, match="max_sweeps=2"):
        res = tb.eikonal_solve(cost, slope, goal, resolution=1.0, max_sweeps=2)
    assert res.sweeps.tolist() == [2] and math.isinf(res.residual[0])
    assert np.isfinite(res.phi[0, 0, :3]).all() and np.isinf(res.phi[0, 0, 3:]).all()


def test_tiles_stop_independently_like_the_reference(tb, nb, rng):
    """A batch of tiles: same sweeps per tile, φ within float32 rounding, same +inf set as the reference."""
    t, h, w = 3, 12, 17
    cost = (1.0 + rng.random((t, h, w)) * 2.0).astype(np.float32)
    cost[0, 2:10, 8] = np.inf
    cost[2, :, 5] = np.inf
    slope = (rng.normal(size=(t, h, w, 2)) * 0.7).astype(np.float32)
    goal = np.zeros((t, h, w), bool)
    goal[0, 6, 1] = goal[1, 0, 0] = goal[1, 11, 16] = goal[2, 3, 2] = True
    want = nb.eikonal_solve(cost, slope, goal, resolution=0.1)
    got = tb.eikonal_solve(cost, slope, goal, resolution=0.1)
    assert got.sweeps.tolist() == want.sweeps.tolist()
    assert len(set(got.sweeps.tolist())) > 1  # the tiles really stop at different sweeps
    assert np.array_equal(np.isinf(got.phi), np.isinf(want.phi))
    fin = np.isfinite(want.phi)
    np.testing.assert_allclose(got.phi[fin], want.phi[fin], rtol=2e-6, atol=1e-6)
    assert (got.residual < 1e-5).all()
