"""Tests of the NumPy reference cost-to-go solver (SPEC §4).

Hand-computed 3 × 3 goldens, then independent oracles at r = 0.1 m (grids ≤ 160 × 100): flat
ground against the Euclidean distance to a goal disc, an isotropic field with obstacles against
scikit-fmm, the uniform slope plane (convex: straight lines; non-convex: the convexified zig-zag
value), first-order convergence under refinement, the +inf conventions, convergence reporting,
and argument validation through ``leap.get_backend('numpy')``. Measured errors are recorded in
``docs/eikonal.md``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

import leap
from leap import constants as C
from leap import eikonal_stencil as S
from leap.backends.numpy import eikonal as E

SQRT2 = math.sqrt(2.0)


def solve(cost, goal, *, resolution, slope=None, **kw):
    """Solve one tile given as (H, W) arrays; returns (phi float64 (H, W), sweeps, residual)."""
    cost = np.asarray(cost, np.float32)
    if slope is None:
        slope = np.zeros((*cost.shape, 2), np.float32)
    res = E.solve(
        cost[None],
        np.asarray(slope, np.float32)[None],
        np.asarray(goal, bool)[None],
        resolution=resolution,
        **kw,
    )
    return res.phi[0].astype(np.float64), int(res.sweeps[0]), float(res.residual[0])


def centres(h, w, r):
    """Cell-centre coordinates X, Y [m], each (H, W)."""
    iy, ix = np.mgrid[0:h, 0:w]
    return (ix + 0.5) * r, (iy + 0.5) * r


def slope_plane(h, w, k):
    """s = sqrt(w_h)·∇h for the plane h = k·x, shape (H, W, 2)."""
    s = np.zeros((h, w, 2), np.float32)
    s[..., 0] = math.sqrt(C.W_H) * k
    return s


@pytest.fixture(scope="module")
def backend():
    return leap.get_backend("numpy")


# ------------------------------------------------------------------------------------------------
# Hand-computed goldens
# ------------------------------------------------------------------------------------------------
def test_golden_3x3_corner_goal_k9():
    """Flat 3 × 3, goal in the corner, K = 9: every value of the triangle update by hand."""
    r = 0.1
    goal = np.zeros((3, 3), bool)
    goal[0, 0] = True
    phi, sweeps, residual = solve(np.ones((3, 3)), goal, resolution=r, samples=9)
    # Axis neighbours of the goal: |p| = r, c = 1. Cells on the axes: 2r (straight line).
    # (1, 1): pure diagonal to the goal, √2·r (any t > 0 mixes in a neighbour worth r: larger).
    # (2, 1): triangle of (1, 1) [√2 r] and (1, 0) [r]: p = r·(−1, −t), so
    #   f(t)/r = sqrt(1 + t²) + (1 − t)·√2 + t·1, minimal at t ≈ 0.455 between the samples
    #   t = 3/8: 1.068000 + 0.883883 + 0.375 = 2.326883,  t = 1/2: 1.118034 + 0.707107 + 0.5 = 2.325141;
    #   the other triangles give ≥ 1 + √2 = 2.414214. So φ(2, 1) = φ(1, 2) = 2.325141·r.
    # (2, 2): diagonal through (1, 1): 2√2·r (exact Euclidean; the mixed candidates are larger).
    f_half = math.sqrt(1.25) + SQRT2 / 2 + 0.5
    expected = r * np.array([[0.0, 1.0, 2.0], [1.0, SQRT2, f_half], [2.0, f_half, 2 * SQRT2]])
    np.testing.assert_allclose(phi, expected, rtol=1e-6)
    assert abs(f_half - 2.325141) < 1e-6
    # Sweep 1 reaches the goal's neighbours, sweep 2 the far cells (final values), sweep 3 changes nothing.
    assert sweeps == 3 and residual == 0.0


def test_golden_3x3_k2_is_dijkstra():
    """K = 2 is 8-neighbour Dijkstra: the knight-move cell costs 1 + √2 cells, not √5."""
    goal = np.zeros((3, 3), bool)
    goal[0, 0] = True
    phi, _, _ = solve(np.ones((3, 3)), goal, resolution=1.0, samples=2)
    expected = np.array([[0, 1, 2], [1, SQRT2, 1 + SQRT2], [2, 1 + SQRT2, 2 * SQRT2]])
    np.testing.assert_allclose(phi, expected, rtol=1e-6)


def test_golden_3x3_centre_goal_slope():
    """Goal in the centre, s = (0.5, 0), a = 1: each neighbour's straight step cost by hand."""
    r = 0.2
    goal = np.zeros((3, 3), bool)
    goal[1, 1] = True
    slope = np.zeros((3, 3, 2))
    slope[..., 0] = 0.5
    phi, _, _ = solve(np.ones((3, 3)), goal, resolution=r, slope=slope)
    # Along ±x: r·(1 + 0.5²) = 1.25 r. Along ±y: s·d = 0, r. Diagonals: |p| = √2 r,
    # (s·d)² = (0.5/√2)² = 0.125, so √2 r·1.125 = 1.590990 r. Mixed candidates are larger, e.g.
    # towards (goal, (0, ±1)) at t = 1/8: (1.32877 + 0.25/1.32877 + 0.125)·r = 1.64191 r.
    axis_x, axis_y, diag = 1.25 * r, r, SQRT2 * 1.125 * r
    expected = np.array([[diag, axis_y, diag], [axis_x, 0.0, axis_x], [diag, axis_y, diag]])
    np.testing.assert_allclose(phi, expected, rtol=1e-6)


# ------------------------------------------------------------------------------------------------
# Oracles
# ------------------------------------------------------------------------------------------------
def test_flat_ground_is_distance_to_goal_disc():
    """Flat 160 × 100 at 0.1 m: φ ≈ distance to a 0.5 m goal disc (max 0.085 m, mean 0.046 m)."""
    r, h, w = 0.1, 100, 160
    x, y = centres(h, w, r)
    rho = np.hypot(x - 4.8, y - 4.5)
    goal = rho <= 0.5
    phi, _, residual = solve(np.ones((h, w)), goal, resolution=r)
    err = (phi - np.maximum(0.0, rho - 0.5))[~goal]
    assert residual < C.EIKONAL_TOL
    # Dominated by snapping the disc to whole cells (≤ one cell) and the source's curvature.
    assert np.abs(err).max() < r
    assert np.abs(err).mean() < 0.055
    assert err.min() > -1e-6  # interpolating a convex distance never underestimates it
    # Against the exact distance to the discrete goal set, the solver's own error
    # (measured: max 0.046 m, mean 0.021 m).
    to_set = ndimage.distance_transform_edt(~goal, sampling=r)
    err_set = (phi - to_set)[~goal]
    assert np.abs(err_set).max() < 0.055 and np.abs(err_set).mean() < 0.025


@pytest.mark.parametrize("field", ["uniform", "smooth"])
def test_isotropic_obstacles_against_skfmm(field):
    """w_h = 0 with walls: φ agrees with scikit-fmm's travel time at speed 1/a (mean rel. < 2 %)."""
    skfmm = pytest.importorskip("skfmm")
    r, h, w = 0.1, 100, 160
    x, y = centres(h, w, r)
    rho = np.hypot(x - 3.0, y - 5.0)
    goal = rho <= 0.5
    walls = np.zeros((h, w), bool)
    walls[20:80, 60:66] = True
    walls[0:40, 110:116] = True
    walls[60:100, 110:116] = True
    if field == "uniform":
        a = np.ones((h, w))
    else:
        noise = ndimage.gaussian_filter(np.random.default_rng(0).random((h, w)), 8)
        a = 1.0 + 2.0 * (noise - noise.min()) / (noise.max() - noise.min())  # smooth, in [1, 3]
    cost = np.where(walls, np.inf, a)
    phi, _, _ = solve(cost, goal, resolution=r)

    travel = skfmm.travel_time(np.ma.MaskedArray(rho - 0.5, mask=walls), 1.0 / a, dx=r, order=2)
    travel = np.ma.filled(travel, np.inf)
    assert np.array_equal(np.isfinite(phi), np.isfinite(travel) | goal)
    both = ~goal & np.isfinite(phi)
    rel = np.abs(phi[both] - travel[both]) / travel[both]
    # Measured: mean 1.45 % (uniform) / 1.28 % (smooth); max 4.5 % / 10.5 % beyond 1 m, at wall
    # corners, where the 4-neighbour FMM and the 8-neighbour triangle update differ most.
    assert rel.mean() < 0.02
    assert rel[travel[both] > 1.0].max() < 0.12


def test_slope_plane_convex_straight_lines():
    """h = k·x, w_h·k² = 0.98 ≤ a: φ = |x − g|·(1 + w_h k² cos²θ) (≤ 4.3 % beyond 1 m, mean 0.45 %)."""
    r, h, w, k = 0.1, 100, 160, 1.4
    x, y = centres(h, w, r)
    goal = np.zeros((h, w), bool)
    goal[50, 80] = True
    dx, dy = x - x[50, 80], y - y[50, 80]
    rho = np.hypot(dx, dy)
    cos2 = np.divide(dx * dx, rho * rho, out=np.zeros_like(rho), where=rho > 0)
    # Along a straight line c is constant: ∫ c ds = |x − g|·(a + w_h k² cos²θ).
    exact = rho * (1.0 + C.W_H * k * k * cos2)
    phi, _, _ = solve(np.ones((h, w)), goal, resolution=r, slope=slope_plane(h, w, k))
    far = rho > 1.0
    rel = (phi[far] - exact[far]) / exact[far]
    assert rel.min() > -1e-6  # never below the straight-line optimum
    assert rel.max() < 0.05
    assert np.abs(rel).mean() < 0.006


@pytest.mark.parametrize("k", [2.0, 3.0])
def test_slope_plane_nonconvex_is_convexified(k):
    """h = k·x with w_h·k² > a: along the slope φ grows by 2·sqrt(a·w_h·k²) per metre, not a + w_h k²."""
    r, h, w = 0.1, 100, 160
    x, _ = centres(h, w, r)
    goal = np.zeros((h, w), bool)
    goal[50, 80] = True
    phi, _, _ = solve(np.ones((h, w)), goal, resolution=r, slope=slope_plane(h, w, k))
    dist = np.abs(x[50] - x[50, 80])
    far = dist > 1.0
    per_metre = phi[50, far] / dist[far]
    zigzag, straight = 2.0 * math.sqrt(C.W_H * k * k), 1.0 + C.W_H * k * k
    # Measured: k = 2: 2.8284 … 2.8352 (exact 2.8284); k = 3: 4.2535 … 4.2848 (exact 4.2426).
    np.testing.assert_allclose(per_metre, zigzag, rtol=0.011)
    assert per_metre.max() < straight - 0.1


def test_first_order_convergence_under_refinement():
    """Slope 1.4 plane, 0.5 m goal disc, r = 0.2/0.1/0.05 m on 8 × 5 m: the error halves with r."""
    k, radius, g = 1.4, 0.5, np.array([2.5, 2.5])
    b = C.W_H * k * k
    theta = np.linspace(0.0, 2 * np.pi, 1000, endpoint=False)
    rim = g + radius * np.stack([np.cos(theta), np.sin(theta)], -1)  # (1000, 2)
    max_err, mean_err = [], []
    for r in (0.2, 0.1, 0.05):
        h, w = round(5.0 / r), round(8.0 / r)
        x, y = centres(h, w, r)
        goal = np.hypot(x - g[0], y - g[1]) <= radius
        phi, _, _ = solve(np.ones((h, w)), goal, resolution=r, slope=slope_plane(h, w, k))
        # Exact (convex metric): the cheapest straight line to the disc rim, F(v) = |v| + b·v_x²/|v|.
        exact = np.full((h, w), np.inf)
        for chunk in np.array_split(rim, 10):
            vx, vy = x[..., None] - chunk[:, 0], y[..., None] - chunk[:, 1]
            n = np.hypot(vx, vy)
            exact = np.minimum(exact, (n + b * vx * vx / n).min(-1))
        far = np.hypot(x - g[0], y - g[1]) > radius + 0.2
        err = np.abs(phi - exact)[far]
        max_err.append(err.max())
        mean_err.append(err.mean())
    order_max = np.log2(np.array(max_err[:-1]) / np.array(max_err[1:]))
    order_mean = np.log2(np.array(mean_err[:-1]) / np.array(mean_err[1:]))
    # Measured: max 0.206/0.104/0.051 m, mean 0.166/0.081/0.040 m: orders 0.99–1.04.
    assert np.all((order_max > 0.8) & (order_max < 1.3)), order_max
    assert np.all((order_mean > 0.8) & (order_mean < 1.3)), order_mean
    assert max_err[-1] < 0.06


# ------------------------------------------------------------------------------------------------
# +inf conventions
# ------------------------------------------------------------------------------------------------
def test_infeasible_cells_and_unreachable_pocket_are_inf():
    """Infeasible cells and a feasible pocket walled off from the goal get +inf; the rest is finite."""
    cost = np.ones((12, 12))
    cost[3:9, 3] = cost[3:9, 8] = cost[3, 3:9] = cost[8, 3:9] = np.inf  # a closed ring
    goal = np.zeros((12, 12), bool)
    goal[0, 0] = True
    phi, _, residual = solve(cost, goal, resolution=0.1)
    pocket = np.zeros((12, 12), bool)
    pocket[4:8, 4:8] = True
    assert np.isinf(phi[np.isinf(cost)]).all()
    assert np.isinf(phi[pocket]).all()
    assert np.isfinite(phi[~pocket & np.isfinite(cost)]).all()
    assert residual < C.EIKONAL_TOL


def test_all_infeasible_tile_is_inf_except_goal():
    """An all-infeasible tile is +inf everywhere, except the goal cell pinned to 0 (documented)."""
    goal = np.zeros((4, 5), bool)
    goal[2, 2] = True
    phi, sweeps, residual = solve(np.full((4, 5), np.inf), goal, resolution=0.1)
    assert phi[2, 2] == 0.0
    assert np.isinf(phi[~goal]).all()
    assert sweeps == 1 and residual == 0.0


def test_empty_goal_mask_gives_all_inf():
    """Without goal cells nothing is reachable: φ is +inf everywhere after one sweep."""
    phi, sweeps, residual = solve(np.ones((4, 5)), np.zeros((4, 5), bool), resolution=0.1)
    assert np.isinf(phi).all()
    assert sweeps == 1 and residual == 0.0


def test_goal_on_infeasible_cell_is_still_reached():
    """A goal cell with cost +inf stays 0 and its feasible neighbours reach it (documented)."""
    cost = np.ones((3, 4))
    cost[1, 1] = np.inf
    goal = np.zeros((3, 4), bool)
    goal[1, 1] = True
    phi, _, _ = solve(cost, goal, resolution=0.5)
    assert phi[1, 1] == 0.0 and phi[1, 2] == pytest.approx(0.5) and phi[0, 0] == pytest.approx(0.5 * SQRT2)


# ------------------------------------------------------------------------------------------------
# Convergence reporting, batching, best_step (leap.eikonal_stencil)
# ------------------------------------------------------------------------------------------------
def test_sweep_cap_reports_unconverged_and_warns():
    """Capping a 1 × 40 corridor at 10 sweeps leaves the far cells +inf, residual +inf, and warns."""
    goal = np.zeros((1, 40), bool)
    goal[0, 0] = True
    with pytest.warns(RuntimeWarning, match="max_sweeps=10"):
        phi, sweeps, residual = solve(np.ones((1, 40)), goal, resolution=0.1, max_sweeps=10)
    assert sweeps == 10 and residual == math.inf  # sweep 10 still reached a new cell
    np.testing.assert_allclose(phi[0, :11], 0.1 * np.arange(11), rtol=1e-6)
    assert np.isinf(phi[0, 11:]).all()


def test_default_cap_and_tiles_stop_independently():
    """A batch solves each tile as if alone: per-tile sweeps differ; the default cap is 4·(H + W)."""
    assert S.default_max_sweeps(100, 160) == 1040
    cost = np.ones((3, 6, 30), np.float32)
    cost[1, :, 15] = np.inf
    cost[1, 5, 15] = 1.0  # tile 1: a wall with one gap
    slope = np.zeros((3, 6, 30, 2), np.float32)
    slope[2, ..., 1] = 0.7
    goal = np.zeros((3, 6, 30), bool)
    goal[0, 0, 0] = goal[1, 0, 17] = goal[2, 3, 15] = True
    batch = E.solve(cost, slope, goal, resolution=0.1)
    for t in range(3):
        alone = E.solve(cost[t : t + 1], slope[t : t + 1], goal[t : t + 1], resolution=0.1)
        np.testing.assert_array_equal(batch.phi[t], alone.phi[0])
        assert batch.sweeps[t] == alone.sweeps[0]
    assert len(set(batch.sweeps.tolist())) == 3
    assert batch.sweeps.dtype == np.int64 and batch.residual.dtype == np.float64
    assert (batch.residual < C.EIKONAL_TOL).all()


def test_chunked_solve_matches_unchunked(monkeypatch):
    """Solving the batch one tile per chunk (small memory budget) gives identical output."""
    rng = np.random.default_rng(3)
    cost = (1 + rng.random((3, 8, 9))).astype(np.float32)
    slope = rng.normal(size=(3, 8, 9, 2)).astype(np.float32)
    goal = np.zeros((3, 8, 9), bool)
    goal[:, 4, 4] = True
    full = E.solve(cost, slope, goal, resolution=0.1)
    monkeypatch.setattr(E, "_CHUNK_BYTES", 1)
    chunked = E.solve(cost, slope, goal, resolution=0.1)
    np.testing.assert_array_equal(full.phi, chunked.phi)
    np.testing.assert_array_equal(full.sweeps, chunked.sweeps)


def test_active_cell_sweeps_are_bit_identical_to_dense_sweeps(monkeypatch):
    """Recomputing only cells next to a change gives bit-identical φ, sweeps and residuals."""
    rng = np.random.default_rng(11)
    cost = (1 + 2 * ndimage.gaussian_filter(rng.random((2, 30, 40)), (0, 2, 2))).astype(np.float32)
    cost[rng.random((2, 30, 40)) < 0.08] = np.inf
    cost[:, 5:25, 20] = np.inf
    slope = (rng.normal(size=(2, 30, 40, 2)) * 1.5).astype(np.float32)
    goal = np.zeros((2, 30, 40), bool)
    goal[0, 15, 3] = goal[1, 2, 38] = True
    results = []
    for fraction in (-1.0, 2.0):  # always dense, never dense
        monkeypatch.setattr(E, "_DENSE_FRACTION", fraction)
        results.append(E.solve(cost, slope, goal, resolution=0.1))
    dense, active = results
    np.testing.assert_array_equal(dense.phi, active.phi)
    np.testing.assert_array_equal(dense.sweeps, active.sweeps)
    np.testing.assert_array_equal(dense.residual, active.residual)


def test_best_step_value_is_the_fixed_point():
    """At the converged φ, best_step's value equals φ on reachable non-goal cells (within tol)."""
    rng = np.random.default_rng(7)
    h, w, r = 12, 15, 0.1
    cost = (1.0 + ndimage.gaussian_filter(rng.random((h, w)), 2) * 3).astype(np.float32)
    cost[2:10, 7] = np.inf
    slope = (rng.normal(size=(h, w, 2)) * 0.8).astype(np.float32)
    goal = np.zeros((h, w), bool)
    goal[6, 2] = True
    phi, _, _ = solve(cost, goal, resolution=r, slope=slope)
    iy, ix = np.nonzero(np.isfinite(phi) & ~goal)
    step = S.best_step(phi, cost, slope, np.stack([ix, iy], -1), resolution=r)
    np.testing.assert_allclose(step.value, phi[iy, ix], atol=2 * C.EIKONAL_TOL, rtol=1e-6)
    assert ((step.k >= 0) & (step.k < 8)).all() and ((step.t >= 0) & (step.t <= 1)).all()
    lengths = np.linalg.norm(step.step, axis=1)
    assert ((lengths >= r - 1e-12) & (lengths <= r * SQRT2 + 1e-12)).all()
    # An infeasible cell has no step.
    wall = S.best_step(phi, cost, slope, np.array([[7, 5]]), resolution=r)
    assert np.isinf(wall.value[0]) and wall.k[0] == -1 and not wall.step.any()


# ------------------------------------------------------------------------------------------------
# Through the API
# ------------------------------------------------------------------------------------------------
def test_api_round_trip(backend):
    """Backend.eikonal_solve / eikonal return the module's result (float32 φ, host sweeps)."""
    cost = np.ones((2, 5, 6), np.float32)
    slope = np.zeros((2, 5, 6, 2), np.float32)
    goal = np.zeros((2, 5, 6), bool)
    goal[:, 0, 0] = True
    res = backend.eikonal_solve(cost, slope, goal, resolution=0.1)
    assert res.phi.dtype == np.float32 and res.phi.shape == (2, 5, 6)
    assert res.sweeps.shape == (2,) and res.residual.shape == (2,)
    np.testing.assert_array_equal(backend.eikonal(cost, slope, goal, resolution=0.1), res.phi)
    assert res.phi[0, 0, 5] == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        (lambda a: a.update(cost=a["cost"][0]), ValueError, "cost must have shape"),
        (lambda a: a.update(cost=a["cost"].astype(np.float64)), TypeError, "cost must have dtype float32"),
        (lambda a: a["cost"].__setitem__((0, 0, 0), np.nan), ValueError, "cost must be free of NaN"),
        (lambda a: a["cost"].__setitem__((0, 0, 0), 0.5), ValueError, "cost must be ≥ 1"),
        (lambda a: a.update(slope=a["slope"][..., :1]), ValueError, "slope must have shape"),
        (lambda a: a["slope"].__setitem__((0, 0, 0, 0), np.inf), ValueError, "slope must be finite"),
        (
            lambda a: a.update(goal_mask=a["goal_mask"].astype(np.float32)),
            TypeError,
            "goal_mask must have dtype bool",
        ),
        (lambda a: a.update(goal_mask=a["goal_mask"][:, :4]), ValueError, "goal_mask must have shape"),
        (lambda a: a.update(resolution=0.0), ValueError, "resolution"),
        (lambda a: a.update(samples=1), ValueError, "samples"),
        (lambda a: a.update(tol=-1.0), ValueError, "tol"),
        (lambda a: a.update(max_sweeps=0), ValueError, "max_sweeps"),
    ],
)
def test_api_rejects_bad_arguments(backend, change, error, match):
    """Bad shapes, dtypes, NaN/inf, cost < 1 and bad scalars raise errors naming the argument."""
    args = {
        "cost": np.ones((1, 5, 6), np.float32),
        "slope": np.zeros((1, 5, 6, 2), np.float32),
        "goal_mask": np.zeros((1, 5, 6), bool),
        "resolution": 0.1,
    }
    change(args)
    with pytest.raises(error, match=match):
        backend.eikonal_solve(args.pop("cost"), args.pop("slope"), args.pop("goal_mask"), **args)
