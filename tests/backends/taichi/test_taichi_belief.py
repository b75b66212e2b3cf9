"""Belief maps on the Taichi backend (§8): hand-computed update and view, and the reference's numbers."""

from __future__ import annotations

import numpy as np
import pytest

from leap import constants as C

FINE = C.FINE  # r = 0.1 m, α = 0.93, λ = 0.01, L = 48, V = 32


def _state(tb, xy):
    state = tb.belief_init(len(xy), FINE)
    tb.belief_reset(state, np.ones(len(xy), bool), np.asarray(xy, np.float32))
    return state


def _update(tb, state, xy, points=None):
    n = len(xy)
    pts = np.zeros((n, 0, 3), np.float32) if points is None else np.asarray(points, np.float32)
    tb.belief_update(
        state,
        agent_xy=np.asarray(xy, np.float32),
        points=pts,
        point_mask=np.ones(pts.shape[:2], bool),
        goal_points=np.zeros((n, 0, 3), np.float32),
        goal_mask=np.zeros((n, 0), bool),
    )


def test_reset_centres_and_clears_only_masked(tb):
    """Reset puts the agent's cell floor(xy/r) in stored cell L//2 and clears only the masked grids."""
    state = tb.belief_init(2, FINE)
    state.stats[...] = 7.0
    tb.belief_reset(state, np.array([True, False]), np.array([[2.02, 3.03], [-1.0, -1.0]], np.float32))
    assert state.origin[0].tolist() == [20 - 24, 30 - 24]
    assert state.origin[1].tolist() == [0, 0] and (state.stats[1] == 7.0).all()
    assert (state.stats[0] == 0.0).all()


def test_update_decay_diffusion_scatter_by_hand(tb):
    """One point then one empty step: n = 1 → 0.93·(1 − 4λ) at the cell, 0.93·λ at each neighbour; V = 0.93 + 1."""
    xy = [[2.02, 3.03]]  # world cell (20, 30) → stored (24, 24)
    state = _state(tb, xy)
    _update(tb, state, xy, [[[2.25, 3.05, 0.5]]])  # world cell (22, 30) → stored [iy, ix] = [24, 26]
    n, s1, s2, g, v = state.stats[0]
    assert n[24, 26] == 1.0 and s1[24, 26] == 0.5 and s2[24, 26] == 0.25
    assert v[24, 24] == 1.0 and n.sum() == 1.0 and g.sum() == 0.0
    _update(tb, state, xy)
    n, s1, s2, g, v = state.stats[0]
    assert n[24, 26] == pytest.approx(0.93 * (1 - 4 * 0.01), rel=1e-6)
    for iy, ix in ((23, 26), (25, 26), (24, 25), (24, 27)):
        assert n[iy, ix] == pytest.approx(0.93 * 0.01, rel=1e-6)
    assert s1[24, 26] == pytest.approx(0.5 * 0.93 * 0.96, rel=1e-6)
    assert n.sum() == pytest.approx(0.93, rel=1e-6)  # zero flux: diffusion conserves Σn
    assert v[24, 24] == pytest.approx(1.93, rel=1e-6) and v[24, 25] == 0.0  # visits do not diffuse


def test_scroll_keeps_cells_attached_to_the_world(tb):
    """Moving one cell along +x shifts the stored content by one cell towards −x; the origin follows."""
    xy = [[2.02, 3.03]]
    state = _state(tb, xy)
    _update(tb, state, xy, [[[2.25, 3.05, 0.5]]])
    _update(tb, state, [[2.12, 3.03]])  # agent now in world cell (21, 30)
    assert state.origin[0].tolist() == [21 - 24, 6]
    n = state.stats[0, 0]
    assert n[24, 25] == pytest.approx(0.93 * 0.96, rel=1e-6)  # world cell (22, 30) is now stored ix 25
    assert state.stats[0, 4, 24, 23] == pytest.approx(0.93, rel=1e-6)  # the old visit, one cell back


def test_view_by_hand_and_rotated(tb):
    """A cell with one point z = 0.5 at foot level 0 reads μ̂ = 0.25, σ̂ = 0.75; unobserved cells read (0, 1, 0, 0, 0)."""
    xy = np.array([[2.02, 3.03]], np.float32)
    state = _state(tb, xy)
    _update(tb, state, xy, [[[2.25, 3.05, 0.5]]])
    foot = np.zeros(1, np.float32)
    view = tb.belief_view(state, agent_xy=xy, yaw=np.zeros(1, np.float32), foot_z=foot)
    assert view.shape == (1, 5, 32, 32) and view.dtype == np.float32
    # yaw 0: view cell (i, j) = (18, 16) is centred at (2.27, 3.08), in world cell (22, 30).
    np.testing.assert_allclose(view[0, :, 18, 16], [0.25, 0.75, 1.0, 0.0, 0.0], rtol=1e-6)
    # yaw π/2: heading +y, j to the left (−x): (i, j) = (16, 13) is centred at (2.27, 3.08).
    turned = tb.belief_view(state, agent_xy=xy, yaw=np.full(1, np.pi / 2, np.float32), foot_z=foot)
    np.testing.assert_allclose(turned[0, :, 16, 13], [0.25, 0.75, 1.0, 0.0, 0.0], rtol=1e-6)
    # Far from any point, at a foot level whose square is not exact in float32: exactly the prior.
    far = tb.belief_view(state, agent_xy=xy, yaw=np.zeros(1, np.float32), foot_z=np.full(1, 0.37, np.float32))
    assert far[0, :, 0, 0].tolist() == [0.0, 1.0, 0.0, 0.0, 0.0]


def test_matches_reference_bit_for_bit(tb, nb, rng):
    """Random steps with scrolls, goal hits and dropped points give the reference's stats and views exactly."""
    for scale in (C.FINE, C.COARSE):
        n, p, q = 3, 120, 10
        xy = rng.uniform(1, 5, (n, 2)).astype(np.float32)
        states = [b.belief_init(n, scale) for b in (nb, tb)]
        for b, s in zip((nb, tb), states, strict=True):
            b.belief_reset(s, np.ones(n, bool), xy)
        for _ in range(3):
            xy = (xy + rng.normal(0, 4 * scale.resolution, (n, 2))).astype(np.float32)
            pts = np.concatenate(
                [
                    xy[:, None] + rng.normal(0, 12 * scale.resolution, (n, p, 2)),
                    rng.normal(0.3, 0.4, (n, p, 1)),
                ],
                -1,
            ).astype(np.float32)
            pm = rng.random((n, p)) < 0.8
            pts[~pm] = np.inf
            gp = pts[:, :q].copy()
            gm = rng.random((n, q)) < 0.5
            gp[~gm] = np.inf
            for b, s in zip((nb, tb), states, strict=True):
                b.belief_update(s, agent_xy=xy, points=pts, point_mask=pm, goal_points=gp, goal_mask=gm)
            assert np.array_equal(states[0].origin, states[1].origin)
            assert np.array_equal(states[0].stats, states[1].stats)
        yaw = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
        foot = rng.normal(0, 0.3, n).astype(np.float32)
        views = [
            b.belief_view(s, agent_xy=xy, yaw=yaw, foot_z=foot) for b, s in zip((nb, tb), states, strict=True)
        ]
        assert np.array_equal(views[0], views[1])
