"""The Warp eikonal solver (§4): hand-computed goldens, per-tile convergence, the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

import leap
from leap.backends.warp import eikonal as we


def _strip(cost_row, goal_ix, *, slope_x=0.0):
    """A 1 × W tile (T = 1) with the given costs, one goal cell and a uniform slope s_x."""
    cost = np.asarray(cost_row, np.float32)[None, None, :]
    slope = np.zeros((*cost.shape, 2), np.float32)
    slope[..., 0] = slope_x
    goal = np.zeros(cost.shape, bool)
    goal[0, 0, goal_ix] = True
    return cost, slope, goal


def test_strip_distance_and_sweeps(backend):
    """1 × 5 strip, a = 1, r = 1, goal at ix = 0: φ = ix; 4 sweeps move the front, the 5th changes nothing."""
    res = backend.eikonal_solve(*_strip([1] * 5, 0), resolution=1.0)
    np.testing.assert_allclose(res.phi[0, 0], [0, 1, 2, 3, 4], atol=1e-6)
    assert res.sweeps.tolist() == [5] and res.residual.tolist() == [0.0]


def test_cost_and_slope_scale_the_distance(backend):
    """a = 2 doubles φ; a slope s = (0.5, 0) along the strip costs |p|·(1 + 0.25) per step (r = 0.5)."""
    res = backend.eikonal_solve(*_strip([2] * 4, 0), resolution=0.5)
    np.testing.assert_allclose(res.phi[0, 0], [0, 1, 2, 3], atol=1e-6)
    res = backend.eikonal_solve(*_strip([1] * 4, 3, slope_x=0.5), resolution=0.5)
    np.testing.assert_allclose(res.phi[0, 0], [3 * 0.625, 2 * 0.625, 0.625, 0], atol=1e-6)


def test_diagonal_is_sqrt2(backend):
    """3 × 3 flat tile, goal at the centre, r = 1: axis cells 1, corner cells √2 (the t = 1 sample)."""
    cost = np.ones((1, 3, 3), np.float32)
    goal = np.zeros((1, 3, 3), bool)
    goal[0, 1, 1] = True
    phi = backend.eikonal(cost, np.zeros((1, 3, 3, 2), np.float32), goal, resolution=1.0)
    s2 = math.sqrt(2)
    np.testing.assert_allclose(phi[0], [[s2, 1, s2], [1, 0, 1], [s2, 1, s2]], atol=1e-6)


def test_infeasible_cells_and_unreachable_are_inf(backend):
    """An infeasible cell (a = +inf) is +inf and cuts the strip: cells behind it are unreachable (+inf)."""
    res = backend.eikonal_solve(*_strip([1, 1, np.inf, 1, 1], 0), resolution=1.0)
    np.testing.assert_allclose(res.phi[0, 0, :2], [0, 1])
    assert np.isinf(res.phi[0, 0, 2:]).all() and res.residual[0] == 0.0


def test_goal_on_infeasible_cell_is_pinned(backend):
    """A goal on an infeasible cell still reads 0, and its feasible neighbours reach it (reference rule)."""
    phi = backend.eikonal(*_strip([np.inf, 1, 1], 0), resolution=1.0)
    np.testing.assert_allclose(phi[0, 0], [0, 1, 2])


def test_tiles_converge_independently(backend):
    """Two tiles in one call stop after their own sweep counts (5 and 3) with their own φ."""
    a, b = _strip([1] * 5, 0), _strip([1] * 5, 2)
    batch = [np.concatenate([x, y]) for x, y in zip(a, b, strict=True)]
    res = backend.eikonal_solve(*batch, resolution=1.0)
    assert res.sweeps.tolist() == [5, 3]
    np.testing.assert_allclose(res.phi[:, 0], [[0, 1, 2, 3, 4], [2, 1, 0, 1, 2]], atol=1e-6)


def test_sweep_cap_reports_unconverged(backend):
    """max_sweeps = 2 stops the front after two cells, reports residual +inf and warns."""
    with pytest.warns(RuntimeWarning, match="max_sweeps=2"):
        res = backend.eikonal_solve(*_strip([1] * 5, 0), resolution=1.0, max_sweeps=2)
    assert res.sweeps.tolist() == [2] and math.isinf(res.residual[0])
    np.testing.assert_allclose(res.phi[0, 0, :3], [0, 1, 2])
    assert np.isinf(res.phi[0, 0, 3:]).all()


def test_default_cap_is_the_shared_one():
    """The default sweep cap is the shared stencil's 4·(H + W), as the reference's."""
    from leap import eikonal_stencil

    assert we.default_max_sweeps is eikonal_stencil.default_max_sweeps
    assert we.default_max_sweeps(100, 160) == 1040


@pytest.mark.parametrize("samples", [2, 9])
def test_matches_numpy_reference(backend, rng, samples):
    """Random costs, slopes and walls: same φ (float32 rounding), same +inf set, same sweep counts."""
    t, h, w = 2, 18, 27
    cost = (1 + 2 * rng.random((t, h, w))).astype(np.float32)
    cost[:, 4:14, 12] = np.inf
    cost[1, :, 20] = np.inf  # cuts tile 1: an unreachable region
    slope = rng.normal(0, 0.7, (t, h, w, 2)).astype(np.float32)
    goal = np.zeros((t, h, w), bool)
    goal[:, 3, 3] = True
    want = leap.get_backend("numpy").eikonal_solve(cost, slope, goal, resolution=0.1, samples=samples)
    got = backend.eikonal_solve(cost, slope, goal, resolution=0.1, samples=samples)
    fin = np.isfinite(want.phi)
    np.testing.assert_array_equal(np.isfinite(got.phi), fin)
    np.testing.assert_allclose(got.phi[fin], want.phi[fin], rtol=2e-6, atol=1e-6)
    np.testing.assert_array_equal(got.sweeps, want.sweeps)
