"""Tests of the waypoint chain (SPEC §5): straight on flat ground, around a wall, the zig-zag of a
non-convex slope, the invariants (steps ≤ 0.1 m, never infeasible, φ never increases), and
``Chain.at_difficulty``."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from leap import constants as C
from leap.backends.numpy import eikonal as E
from leap.terrain import chain as Ch
from leap.terrain.cost import goal_mask_for


def solve_tile(cost, slope, goal, r):
    """φ of one (H, W) tile with the reference solver."""
    return E.solve(cost[None], slope[None], goal[None], resolution=r).phi[0]


def flat(h, w):
    return np.ones((h, w), np.float32), np.zeros((h, w, 2), np.float32)


def check_invariants(chain, phi, r, step=C.CHAIN_STEP):
    """Steps ≤ step, every chain point on a finite-φ cell, φ non-increasing, ends on φ = 0."""
    steps = np.linalg.norm(np.diff(chain.points, axis=0), axis=1)
    assert steps.max() <= step
    cells = np.floor(chain.points.astype(np.float64) / r).astype(int)
    values = phi[cells[:, 1], cells[:, 0]]
    assert np.isfinite(values).all()
    assert (np.diff(values) <= 0).all()
    assert values[-1] == 0.0
    np.testing.assert_allclose(np.diff(chain.arclength), steps, atol=1e-5)


def scheme_cost(chain, cost, slope, r):
    """Σ |Δ|·c(x, Δ/|Δ|) along the chain, with c taken at each segment's start cell (as the update)."""
    p = chain.points.astype(np.float64)
    total = 0.0
    for a, b in itertools.pairwise(p):
        v = b - a
        n = np.linalg.norm(v)
        if n == 0:
            continue
        ix, iy = np.floor((a + 1e-9 * v) / r).astype(int)
        total += n * (cost[iy, ix] + (slope[iy, ix] @ (v / n)) ** 2)
    return total


def test_flat_ground_chain_is_a_straight_line():
    """Flat 80 × 50 at 0.1 m: the chain runs straight to the goal; arc length within 0.2 % of distance."""
    r = 0.1
    cost, slope = flat(50, 80)
    goal_xy = (7.05, 1.05)
    phi = solve_tile(cost, slope, goal_mask_for((50, 80), goal_xy, resolution=r), r)
    start = np.array([0.5, 4.5])
    chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=start)
    check_invariants(chain, phi, r)
    np.testing.assert_allclose(chain.points[0], start)
    np.testing.assert_allclose(chain.points[-1], goal_xy, atol=1e-6)  # the goal cell's centre
    distance = float(np.linalg.norm(np.subtract(goal_xy, start)))
    assert chain.length == pytest.approx(distance, rel=2e-3)  # measured +0.13 %
    u = (np.asarray(goal_xy) - start) / distance
    off_line = (chain.points - start) @ np.array([-u[1], u[0]])
    assert np.abs(off_line).max() < 1.5 * r  # measured 0.104 m: the 9 sampled directions


def test_chain_goes_around_a_wall():
    """A wall x ∈ [4, 4.3] m, y ≥ 1 m between start and goal: the chain passes below its end."""
    r = 0.1
    cost, slope = flat(50, 80)
    cost[10:, 40:43] = np.inf
    phi = solve_tile(cost, slope, goal_mask_for((50, 80), (7.05, 4.05), resolution=r), r)
    chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.5, 4.5))
    check_invariants(chain, phi, r)
    cells = np.floor(chain.points.astype(np.float64) / r).astype(int)
    assert np.isfinite(cost[cells[:, 1], cells[:, 0]]).all()
    at_wall = (cells[:, 0] >= 40) & (cells[:, 0] <= 42)  # the wall's columns x ∈ [4, 4.3)
    assert at_wall.any() and (cells[at_wall, 1] < 10).all()  # passed below its end at y = 1 m
    assert chain.length > 9.0  # a detour: the straight line is 6.57 m
    # The chain realises φ: its cost matches φ(start) within 1 % (measured +0.37 %).
    assert scheme_cost(chain, cost, slope, r) == pytest.approx(float(phi[45, 5]), rel=0.01)


@pytest.mark.parametrize(("k", "length_ratio"), [(2.0, math.sqrt(2.0)), (3.0, math.sqrt(4.5))])
def test_nonconvex_slope_chain_zigzags(k, length_ratio):
    """Uphill h = k·x with w_h k² > 1: the chain zig-zags (length ≈ sqrt(w_h k²)·distance), and its
    cost is the convexified φ, below the straight line that −∇φ would take."""
    r, h, w = 0.1, 50, 80
    cost = np.ones((h, w), np.float32)
    slope = np.zeros((h, w, 2), np.float32)
    slope[..., 0] = math.sqrt(C.W_H) * k
    goal = np.zeros((h, w), bool)
    goal[25, 10] = True
    phi = solve_tile(cost, slope, goal, r)
    chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(7.05, 2.55))
    check_invariants(chain, phi, r)
    distance = 6.0
    # Optimal zig-zag at cos α = sqrt(a/(w_h k²)) from the slope: length = distance / cos α.
    # Measured: k = 2: 8.28 m (exact 8.49); k = 3: 12.48 m (exact 12.73).
    assert chain.length == pytest.approx(length_ratio * distance, rel=0.03)
    cost_along = scheme_cost(chain, cost, slope, r)
    assert cost_along == pytest.approx(float(phi[25, 70]), rel=0.02)  # measured +0.9 % / +1.4 %
    assert cost_along < distance * (1 + C.W_H * k * k) * 0.97  # cheaper than straight uphill


@pytest.mark.parametrize("r", [0.025, 0.2])
def test_steps_never_exceed_the_chain_step(r):
    """At fine (0.025 m) and coarse (0.2 m, diagonal steps 0.28 m split) grids every step ≤ 0.1 m."""
    size = 2.5 if r < 0.1 else 5.0  # 160 × 100 cells at 0.025 m
    h, w = round(size / r), round(1.6 * size / r)
    cost, slope = flat(h, w)
    cost[round(0.2 * size / r) :, round(0.8 * size / r) : round(0.86 * size / r)] = np.inf
    goal_xy = (1.4 * size, 0.4 * size)
    phi = solve_tile(cost, slope, goal_mask_for((h, w), goal_xy, resolution=r), r)
    chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.1 * size, 0.9 * size))
    check_invariants(chain, phi, r)
    np.testing.assert_allclose(chain.points[-1], (np.floor(np.divide(goal_xy, r)) + 0.5) * r, atol=1e-6)


def test_chain_never_enters_infeasible_cells_on_random_terrain():
    """Random costs, slopes and obstacles, random starts: all invariants hold on every chain."""
    rng = np.random.default_rng(5)
    r, h, w = 0.05, 40, 60
    cost = (1.0 + 3.0 * rng.random((h, w))).astype(np.float32)
    cost[rng.random((h, w)) < 0.12] = np.inf
    slope = (rng.normal(size=(h, w, 2)) * 1.5).astype(np.float32)
    slope[np.isinf(cost)] = 0.0
    goal = np.zeros((h, w), bool)
    goal[20, 30] = True
    cost[20, 30] = 1.0
    phi = solve_tile(cost, slope, goal, r)
    iy, ix = np.nonzero(np.isfinite(phi))
    for i in rng.choice(len(iy), size=12, replace=False):
        start = ((ix[i] + rng.random()) * r, (iy[i] + rng.random()) * r)
        chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=start)
        check_invariants(chain, phi, r)


def test_start_on_infeasible_or_unreachable_cell_raises():
    """φ(start) = +inf raises a ValueError saying so; so does a start outside the tile."""
    r = 0.1
    cost, slope = flat(10, 10)
    cost[:, 5] = np.inf
    phi = solve_tile(cost, slope, goal_mask_for((10, 10), (0.15, 0.15), resolution=r), r)
    with pytest.raises(ValueError, match=r"phi\(start_xy\) is \+inf"):
        Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.55, 0.5))  # on the wall
    with pytest.raises(ValueError, match=r"phi\(start_xy\) is \+inf"):
        Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.85, 0.5))  # behind it
    with pytest.raises(ValueError, match="outside the tile"):
        Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(1.2, 0.5))
    with pytest.raises(ValueError, match="slope must have shape"):
        Ch.trace_chain(phi, cost, slope[..., :1], resolution=r, start_xy=(0.35, 0.5))
    with pytest.raises(ValueError, match="step"):
        Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.35, 0.5), step=0.0)


def test_start_in_the_goal_cell():
    """A start inside the goal cell gives a chain of the start and the goal cell's centre."""
    r = 0.1
    cost, slope = flat(5, 5)
    phi = solve_tile(cost, slope, goal_mask_for((5, 5), (0.25, 0.25), resolution=r), r)
    chain = Ch.trace_chain(phi, cost, slope, resolution=r, start_xy=(0.22, 0.27))
    np.testing.assert_allclose(chain.points, [[0.22, 0.27], [0.25, 0.25]], atol=1e-7)


def test_at_difficulty_endpoints_and_interpolation():
    """d = 1 is the start, d = 0 the goal, d = 0.5 the arc-length midpoint, on an L-shaped chain."""
    chain = Ch.Chain.from_points(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]]))
    assert chain.length == pytest.approx(4.0)
    np.testing.assert_allclose(chain.arclength, [0.0, 3.0, 4.0])
    np.testing.assert_allclose(chain.at_difficulty(1.0), [0.0, 0.0])
    np.testing.assert_allclose(chain.at_difficulty(0.0), [3.0, 1.0])
    np.testing.assert_allclose(chain.at_difficulty(0.5), [2.0, 0.0])  # 2 m from the start
    np.testing.assert_allclose(chain.at_difficulty(0.125), [3.0, 0.5])  # 0.5 m from the goal
    batch = chain.at_difficulty(np.array([[1.0, 0.0], [0.5, 0.25]]))
    assert batch.shape == (2, 2, 2) and batch.dtype == np.float32
    np.testing.assert_allclose(batch[1, 1], [3.0, 0.0])
    for bad in (-0.1, 1.5, np.nan):
        with pytest.raises(ValueError, match=r"d must lie in \[0, 1\]"):
            chain.at_difficulty(bad)


def test_chain_validates_its_fields():
    """Mismatched shapes and a non-monotone arc length are rejected; the arrays are read-only."""
    with pytest.raises(ValueError, match="points must have shape"):
        Ch.Chain(points=np.zeros((3, 3)), arclength=np.zeros(3))
    with pytest.raises(ValueError, match="arclength must have shape"):
        Ch.Chain(points=np.zeros((3, 2)), arclength=np.zeros(2))
    with pytest.raises(ValueError, match="non-decreasing"):
        Ch.Chain(points=np.zeros((3, 2)), arclength=np.array([0.0, 2.0, 1.0]))
    chain = Ch.Chain.from_points(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError):
        chain.points[0, 0] = 5.0
    single = Ch.Chain.from_points(np.array([[2.0, 3.0]]))
    assert single.length == 0.0
    np.testing.assert_allclose(single.at_difficulty(0.7), [2.0, 3.0])


def test_cells_on_segment_exact_traversal():
    """A segment's cells in order; a diagonal through a corner skips the two side cells."""
    cells = Ch.cells_on_segment(np.array([0.05, 0.05]), np.array([0.25, 0.12]), 0.1)
    np.testing.assert_array_equal(cells, [[0, 0], [1, 0], [1, 1], [2, 1]])
    diagonal = Ch.cells_on_segment(np.array([0.05, 0.05]), np.array([0.15, 0.15]), 0.1)
    np.testing.assert_array_equal(diagonal, [[0, 0], [1, 1]])
