"""The Warp belief maps (§8): hand-computed goldens for update and view, resets, the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

import leap
from leap import constants as C

F = np.float32
HALF = C.FINE.grid // 2  # 24: the agent's stored cell on both axes


def _step(backend, state, xy, points=(), goals=()):
    """One update with the given (x, y, z) terrain points and (x, y, z) goal points (all real)."""
    n = state.num_envs
    pts = np.asarray(points, F).reshape(n, -1, 3)
    gps = np.asarray(goals, F).reshape(n, -1, 3)
    backend.belief_update(
        state,
        agent_xy=np.asarray(xy, F).reshape(n, 2),
        points=pts,
        point_mask=np.ones(pts.shape[:2], bool),
        goal_points=gps,
        goal_mask=np.ones(gps.shape[:2], bool),
    )


def _fresh(backend, scale, xy):
    state = backend.belief_init(1, scale)
    backend.belief_reset(state, np.ones(1, bool), np.asarray(xy, F).reshape(1, 2))
    return state


def test_reset_centres_and_scatter_bins(backend):
    """Agent at (0.05, 0.05): origin −24; a point at (0.15, 0.05, 0.5) lands in stored [24, 25]; goal and visit too."""
    state = _fresh(backend, C.FINE, (0.05, 0.05))
    assert state.origin.tolist() == [[-HALF, -HALF]]
    _step(
        backend,
        state,
        (0.05, 0.05),
        points=[(0.15, 0.05, 0.5), (10.0, 10.0, 1.0)],
        goals=[(-0.05, 0.05, 1.0)],
    )
    s = state.stats[0]
    assert (s[0, HALF, HALF + 1], s[1, HALF, HALF + 1], s[2, HALF, HALF + 1]) == (1.0, 0.5, 0.25)
    assert s[3, HALF, HALF - 1] == 1.0 and s[4, HALF, HALF] == 1.0
    assert s[0].sum() == 1.0 and s[3].sum() == 1.0 and s[4].sum() == 1.0  # (10, 10) is outside: dropped


def test_decay_and_diffusion(backend):
    """A second step decays by α = 0.93 and diffuses λ = 0.01: centre α(1 − 4λ), neighbours αλ; V = α + 1."""
    state = _fresh(backend, C.FINE, (0.05, 0.05))
    _step(backend, state, (0.05, 0.05), points=[(0.15, 0.05, 0.5)])
    _step(backend, state, (0.05, 0.05))
    n = state.stats[0, 0]
    a, lam = C.FINE.decay, C.FINE.diffusion
    assert n[HALF, HALF + 1] == pytest.approx(a * (1 - 4 * lam), rel=1e-6)
    for iy, ix in ((HALF, HALF), (HALF, HALF + 2), (HALF - 1, HALF + 1), (HALF + 1, HALF + 1)):
        assert n[iy, ix] == pytest.approx(a * lam, rel=1e-6)
    assert n.sum() == pytest.approx(a, rel=1e-6)  # zero flux: diffusion conserves Σn
    assert state.stats[0, 4, HALF, HALF] == pytest.approx(a + 1, rel=1e-6)


def test_zero_flux_at_the_border(backend):
    """A point in the corner cell [0, 0] keeps its mass: it spreads only to its two in-grid neighbours."""
    scale = C.BeliefScale(resolution=0.1, decay=1.0, diffusion=0.1)
    state = _fresh(backend, scale, (0.05, 0.05))
    _step(backend, state, (0.05, 0.05), points=[(-2.35, -2.35, 0.0)])  # world cell −24 → stored 0
    _step(backend, state, (0.05, 0.05))
    n = state.stats[0, 0]
    assert n[0, 0] == pytest.approx(0.8) and n[0, 1] == pytest.approx(0.1) and n[1, 0] == pytest.approx(0.1)


def test_scroll_moves_evidence_with_the_world(backend):
    """Moving the agent one cell +x scrolls the grid: the point's evidence moves one stored cell −x."""
    scale = C.BeliefScale(resolution=0.1, decay=0.5, diffusion=0.0)
    state = _fresh(backend, scale, (0.05, 0.05))
    _step(backend, state, (0.05, 0.05), points=[(0.15, 0.05, 0.5)])
    _step(backend, state, (0.15, 0.05))
    assert state.origin.tolist() == [[1 - HALF, -HALF]]
    assert state.stats[0, 0, HALF, HALF] == 0.5 and state.stats[0, 0].sum() == 0.5
    assert state.stats[0, 4, HALF, HALF - 1] == 0.5 and state.stats[0, 4, HALF, HALF] == 1.0


def test_view_golden_and_unobserved_cells(backend):
    """Yaw π/2, foot 0.2 m: the observed cell reads μ̂ = 0.15, σ̂ = √0.5225; every other cell (0, 1, 0, 0, 0)."""
    state = _fresh(backend, C.FINE, (0.0, 0.0))
    _step(backend, state, (0.0, 0.0), points=[(0.15, 0.05, 0.5)])
    view = backend.belief_view(
        state, agent_xy=np.zeros((1, 2), F), yaw=np.array([math.pi / 2], F), foot_z=np.array([0.2], F)
    )
    # Heading +y: view i along +y, j to the left (−x); world cell (1, 0) is view cell (16, 14).
    np.testing.assert_allclose(view[0, :, 16, 14], [0.15, math.sqrt(0.5225), 1.0, 0.0, 0.0], rtol=1e-6)
    assert view[0, 4, 16, 15] == 1.0  # the agent's visit: world cell (0, 0) is view cell (16, 15)
    others = np.ones((32, 32), bool)
    others[16, 14] = others[16, 15] = False
    assert (view[0, 0][others] == 0).all() and (view[0, 1][others] == 1).all()
    assert (view[0, 2:][:, others] == 0).all()


def test_reset_mask_only_touches_masked_envs(backend):
    """Resetting env 1 of 2 empties and re-centres it and leaves env 0 as it was."""
    state = backend.belief_init(2, C.COARSE)
    xy = np.array([[1.0, 1.0], [5.0, -3.0]], F)
    backend.belief_reset(state, np.ones(2, bool), xy)
    _step(backend, state, xy, points=[[(1.5, 1.5, 0.3)], [(5.5, -3.5, 0.3)]])
    before = state.stats[0].copy()
    backend.belief_reset(state, np.array([False, True]), np.array([[0, 0], [30.0, 30.0]], F))
    np.testing.assert_array_equal(state.stats[0], before)
    assert not state.stats[1].any() and state.origin[1].tolist() == [50 - HALF, 50 - HALF]


@pytest.mark.parametrize("scale", [C.FINE, C.COARSE], ids=["fine", "coarse"])
def test_matches_numpy_reference(backend, rng, scale):
    """A random walk of updates, a reset and a rotated view agree with the NumPy reference (float32 rounding)."""
    ref = leap.get_backend("numpy")
    n, p, q = 4, 200, 16
    xy = rng.uniform(-3, 3, (n, 2)).astype(F)
    states = [b.belief_init(n, scale) for b in (backend, ref)]
    for b, s in zip((backend, ref), states, strict=True):
        b.belief_reset(s, np.ones(n, bool), xy)
    for step in range(5):
        xy = (xy + rng.normal(0, 3 * scale.resolution, (n, 2))).astype(F)
        pts = np.concatenate(
            [xy[:, None] + rng.normal(0, 10 * scale.resolution, (n, p, 2)), rng.normal(0, 1, (n, p, 1))], 2
        ).astype(F)
        mask = rng.random((n, p)) < 0.8
        pts[~mask] = np.inf  # misses carry +inf, masked out
        gps = pts[:, :q].copy()
        gmask = mask[:, :q] & (rng.random((n, q)) < 0.5)
        reset = np.arange(n) == step % n
        for b, s in zip((backend, ref), states, strict=True):
            b.belief_update(s, agent_xy=xy, points=pts, point_mask=mask, goal_points=gps, goal_mask=gmask)
            if step == 2:
                b.belief_reset(s, reset, xy)
    got, want = states
    np.testing.assert_array_equal(got.origin, want.origin)
    np.testing.assert_allclose(got.stats, want.stats, rtol=1e-5, atol=1e-5)
    yaw, fz = rng.uniform(-4, 4, n).astype(F), rng.normal(0, 1, n).astype(F)
    views = [
        b.belief_view(s, agent_xy=xy, yaw=yaw, foot_z=fz) for b, s in zip((backend, ref), states, strict=True)
    ]
    np.testing.assert_allclose(views[0], views[1], rtol=1e-5, atol=1e-5)
