"""The NumPy reference belief maps (SPEC §8): hand-computed goldens and the step semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest

import leap
from leap import constants as C
from leap.backends.numpy import belief

# A tiny scale whose numbers are easy by hand: 0.5 m cells, α = 0.5, λ = 0.1, an 8 × 8 grid
# (the agent sits in stored cell 4) and a 4 × 4 view (offsets ±0.25, ±0.75 m).
TINY = C.BeliefScale(resolution=0.5, decay=0.5, diffusion=0.1, grid=8, view=4)


@pytest.fixture
def backend() -> leap.Backend:
    return leap.get_backend("numpy")


def f32(x) -> np.ndarray:
    return np.asarray(x, np.float32)


def no_goals(n: int) -> dict[str, np.ndarray]:
    return {"goal_points": np.zeros((n, 0, 3), np.float32), "goal_mask": np.zeros((n, 0), bool)}


def step(backend, state, agent_xy, points=None, point_mask=None, goal_points=None, goal_mask=None):
    """One belief_update with defaults (no points, no goals) for the arguments not given."""
    n = state.num_envs
    points = np.zeros((n, 0, 3), np.float32) if points is None else f32(points)
    point_mask = np.ones(points.shape[:2], bool) if point_mask is None else np.asarray(point_mask, bool)
    goals = (
        no_goals(n)
        if goal_points is None
        else {
            "goal_points": f32(goal_points),
            "goal_mask": np.ones(f32(goal_points).shape[:2], bool)
            if goal_mask is None
            else np.asarray(goal_mask, bool),
        }
    )
    backend.belief_update(state, agent_xy=f32(agent_xy), points=points, point_mask=point_mask, **goals)


def fresh(backend, scale, agent_xy):
    state = backend.belief_init(len(agent_xy), scale)
    backend.belief_reset(state, np.ones(len(agent_xy), bool), f32(agent_xy))
    return state


# ------------------------------------------------------------------------------------------------
def test_reset_centres_the_agent_cell():
    """reset: origin = floor(xy / r) − L // 2 (negative positions floor down), grids emptied, unmasked untouched."""
    b = leap.get_backend("numpy")
    state = b.belief_init(3, TINY)
    state.stats[...] = 7.0
    state.origin[...] = 99
    b.belief_reset(state, np.array([True, False, True]), f32([[0.25, 0.25], [5.0, 5.0], [-0.1, 1.3]]))
    np.testing.assert_array_equal(state.origin, [[0 - 4, 0 - 4], [99, 99], [-1 - 4, 2 - 4]])
    assert state.origin.dtype == np.int32
    assert (state.stats[[0, 2]] == 0).all() and (state.stats[1] == 7).all()


def test_two_steps_by_hand(backend):
    """Two full updates (scroll by one cell, decay, diffusion, scatter, goal, visit) match a hand derivation."""
    state = fresh(backend, TINY, [[0.25, 0.25]])  # agent cell (0, 0) → origin (−4, −4)
    # Step 1: p1 in world cell (0, 0) = stored (ix 4, iy 4); p2 in world cell (2, 0) = stored (6, 4).
    step(backend, state, [[0.25, 0.25]], points=[[[0.3, 0.2, 1.0], [1.2, 0.1, 2.0]]])
    st = state.stats[0]
    assert st[0, 4, 4] == 1 and st[1, 4, 4] == 1 and st[2, 4, 4] == 1
    assert st[0, 4, 6] == 1 and st[1, 4, 6] == 2 and st[2, 4, 6] == 4
    assert st[4, 4, 4] == 1 and st.sum() == 1 + 1 + 1 + 1 + 2 + 4 + 1

    # Step 2: the agent walks to world cell (1, 0): origin (−3, −4), everything moves one stored cell
    # to the left (p1 → (3, 4), p2 → (5, 4), old visit → (3, 4)). Decay halves it all; diffusion with
    # λ = 0.1 keeps 1 − 4λ = 0.6 of each isolated cell and gives 0.1 to each of its 4 neighbours;
    # stored (4, 4) neighbours both. Then p3 lands in world cell (1, 0) = stored (4, 4), p4 is masked,
    # p5 is outside the grid, the goal hit lands in world cell (2, 0) = stored (5, 4), the visit in (4, 4).
    step(
        backend,
        state,
        [[0.75, 0.25]],
        points=[[[0.9, 0.4, 3.0], [0.9, 0.4, 50.0], [10.0, 0.2, 5.0]]],
        point_mask=[[True, False, True]],
        goal_points=[[[1.4, 0.3, 0.7]]],
    )
    np.testing.assert_array_equal(state.origin, [[-3, -4]])
    n, s1, s2, g, v = state.stats[0].astype(np.float64)
    expect_n = np.zeros((8, 8))
    expect_n[4, 3] = expect_n[4, 5] = 0.6 * 0.5
    expect_n[4, 4] = 0.1 * 0.5 + 0.1 * 0.5 + 1.0  # both diffusion shares + p3
    for iy, ix in [(3, 3), (5, 3), (4, 2), (3, 5), (5, 5), (4, 6)]:
        expect_n[iy, ix] = 0.1 * 0.5
    np.testing.assert_allclose(n, expect_n, atol=1e-7)
    np.testing.assert_allclose(
        [s1[4, 3], s1[4, 5], s1[4, 4]], [0.6 * 0.5, 0.6 * 1.0, 0.1 * 0.5 + 0.1 * 1.0 + 3.0], atol=1e-6
    )
    np.testing.assert_allclose(
        [s2[4, 3], s2[4, 5], s2[4, 4]], [0.6 * 0.5, 0.6 * 2.0, 0.1 * 0.5 + 0.1 * 2.0 + 9.0], atol=1e-6
    )
    np.testing.assert_allclose(s1[3, 5], 0.1 * 1.0, atol=1e-7)  # p2's share above it
    expect_g = np.zeros((8, 8))
    expect_g[4, 5] = 1.0
    np.testing.assert_array_equal(g, expect_g)
    expect_v = np.zeros((8, 8))
    expect_v[4, 3], expect_v[4, 4] = 0.5, 1.0  # G and V are decayed, never diffused
    np.testing.assert_array_equal(v, expect_v)

    # The view at yaw 0 with the agent at its cell centre puts view-cell centres exactly on cell
    # boundaries (x = 0, 0.5, 1.0, 1.5; y = −0.5, 0, 0.5, 1.0): floor(x + 0.5)-style rounding reads the
    # cell above each tie (half-to-even would read stored ix 3 for x = 0.5). View (i=1, j=1) is world
    # cell (1, 0) = stored (4, 4), (i=2, j=1) is stored (5, 4), (i=0, j=1) is stored (3, 4).
    zt = 1.0
    out = backend.belief_view(state, agent_xy=f32([[0.75, 0.25]]), yaw=f32([0.0]), foot_z=f32([zt]))
    assert out.shape == (1, 5, 4, 4) and out.dtype == np.float32
    for (i, j), (cn, c1, c2, cg, cv) in {
        (1, 1): (1.1, 3.15, 9.25, 0.0, 1.0),
        (2, 1): (0.3, 0.6, 1.2, 1.0, 0.0),
        (0, 1): (0.3, 0.3, 0.3, 0.0, 0.5),
    }.items():
        mu = (1.0 * zt + c1) / (1.0 + cn)  # §8 with κ0 = 1, σ0 = 1
        var = (1.0 * (zt**2 + 1.0) + c2) / (1.0 + cn) - mu**2
        np.testing.assert_allclose(
            out[0, :, i, j], [mu - zt, math.sqrt(var), cn, cg, cv], rtol=2e-6, atol=1e-6
        )
    # Column j = 3 is world y cell 2 = stored iy 6, which nothing reached: the prior exactly.
    np.testing.assert_array_equal(out[0, :, :, 3], np.array([[0, 1, 0, 0, 0]] * 4, np.float32).T)


def test_unobserved_view_is_exactly_the_prior(backend):
    """A fresh grid reads exactly (0, 1, 0, 0, 0) everywhere, whatever the foot level and yaw."""
    state = fresh(backend, C.FINE, [[3.14, -2.7], [100.0, 40.0]])
    out = backend.belief_view(
        state, agent_xy=f32([[3.14, -2.7], [100.0, 40.0]]), yaw=f32([0.3, -2.0]), foot_z=f32([2.345, -7.1])
    )
    expect = np.broadcast_to(np.array([0, 1, 0, 0, 0], np.float32)[None, :, None, None], (2, 5, 32, 32))
    np.testing.assert_array_equal(out, expect)


def test_scroll_keeps_cells_attached_to_the_world(backend):
    """After moving, a cell's statistics stay at its world position; cells scrolled in are empty."""
    scale = C.BeliefScale(resolution=0.5, decay=1.0, diffusion=0.0, grid=8, view=4)
    state = fresh(backend, scale, [[0.25, 0.25]])
    # One point in each of the 64 stored cells, z = 10·ix + iy of its world cell, to track them.
    cx, cy = np.meshgrid(np.arange(-4, 4), np.arange(-4, 4), indexing="xy")
    pts = np.stack([(cx + 0.5) * 0.5, (cy + 0.5) * 0.5, 10.0 * cx + cy], -1).reshape(1, -1, 3)
    step(backend, state, [[0.25, 0.25]], points=pts)
    s1_world = {(x, y): 10.0 * x + y for x in range(-4, 4) for y in range(-4, 4)}
    step(backend, state, [[1.3, -0.7]])  # world cell (2, −2): shift (+2, −2)
    ox, oy = state.origin[0]
    assert (ox, oy) == (2 - 4, -2 - 4)
    for iy in range(8):
        for ix in range(8):
            world = (ox + ix, oy + iy)
            want = s1_world.get(world, 0.0)
            assert state.stats[0, 1, iy, ix] == np.float32(want), (ix, iy)
            assert state.stats[0, 0, iy, ix] == (1.0 if world in s1_world else 0.0)
    # A jump farther than the grid clears everything but the new visit.
    step(backend, state, [[40.0, 40.0]])
    assert state.stats[0, :4].sum() == 0 and state.stats[0, 4].sum() == 1 and state.stats[0, 4, 4, 4] == 1


def test_decay_multiplies_every_statistic(backend):
    """With no new evidence and no diffusion, every channel (incl. G and V) is multiplied by α per step."""
    scale = C.BeliefScale(resolution=0.1, decay=0.93, diffusion=0.0)
    state = fresh(backend, scale, [[0.05, 0.05]])
    step(backend, state, [[0.05, 0.05]], points=[[[0.25, 0.05, 0.4]]], goal_points=[[[0.05, 0.35, 1.0]]])
    before = state.stats.copy()
    step(backend, state, [[0.05, 0.05]])
    expect = before * 0.93
    expect[0, 4, 24, 24] += 1.0  # this step's visit
    np.testing.assert_allclose(state.stats, expect, rtol=1e-6)


def test_diffusion_conserves_mass_with_zero_flux(backend):
    """One diffusion step conserves Σn, ΣS1, ΣS2 even for a cell in the grid's corner (zero flux)."""
    scale = C.BeliefScale(resolution=1.0, decay=1.0, diffusion=0.25, grid=8, view=4)
    state = fresh(backend, scale, [[0.5, 0.5]])  # stored (0, 0) is world cell (−4, −4)
    step(backend, state, [[0.5, 0.5]], points=[[[-3.5, -3.5, 2.0], [2.5, 0.5, -1.0]]])
    totals = state.stats[0, :3].sum(axis=(1, 2))
    step(backend, state, [[0.5, 0.5]])
    np.testing.assert_allclose(state.stats[0, :3].sum(axis=(1, 2)), totals, rtol=1e-6)
    # The corner cell has two neighbours inside: it keeps 1 − 2λ, each inside neighbour gets λ.
    np.testing.assert_allclose(state.stats[0, 0, :2, :2], [[0.5, 0.25], [0.25, 0.0]], atol=1e-7)


def test_points_outside_the_grid_masked_or_nonfinite_are_dropped(backend):
    """Only masked-in, finite points inside the L × L grid count; goal points likewise."""
    state = fresh(backend, C.FINE, [[0.05, 0.05]])  # grid covers world cells −24..23
    pts = [
        [
            [-2.35, 0.05, 1.0],  # world cell −24: first stored column → kept
            [2.35, 0.05, 1.0],  # world cell 23: last stored column → kept
            [2.45, 0.05, 1.0],  # world cell 24: outside
            [-2.45, 0.05, 1.0],  # world cell −25: outside
            [0.05, 0.05, 1.0],  # masked out
            [np.inf, 0.05, 1.0],  # a miss marked as a hit: non-finite, dropped
            [0.05, 0.05, np.inf],
        ]
    ]
    step(
        backend,
        state,
        [[0.05, 0.05]],
        points=pts,
        point_mask=[[True, True, True, True, False, True, True]],
        goal_points=[[[0.05, 2.45, 0.0], [0.05, 2.35, 0.0]]],
        goal_mask=[[True, True]],
    )
    n, g = state.stats[0, 0], state.stats[0, 3]
    assert n.sum() == 2 and n[24, 0] == 1 and n[24, 47] == 1
    assert g.sum() == 1 and g[47, 24] == 1
    assert np.isfinite(state.stats).all()


def test_goal_hits_and_visits_count_per_step(backend):
    """Each goal point adds 1 to G of its cell; each update adds exactly 1 visit in the agent's cell."""
    state = fresh(backend, C.FINE, [[0.05, 0.05]])
    step(
        backend,
        state,
        [[0.05, 0.05]],
        goal_points=[[[1.05, 0.05, 0.5], [1.07, 0.02, 0.9], [0.0, -1.0, 0.2]]],
        goal_mask=[[True, True, False]],
    )
    assert state.stats[0, 3, 24, 34] == 2 and state.stats[0, 3].sum() == 2
    step(backend, state, [[0.15, 0.05]])  # one cell along +x: old visit scrolls to ix 23
    v = state.stats[0, 4]
    np.testing.assert_allclose([v[24, 23], v[24, 24], v.sum()], [0.93, 1.0, 1.93], rtol=1e-6)


def test_view_rotation(backend):
    """A point 1 m to the agent's left at yaw 0 is 1 m ahead at yaw π/2 (heading +y): view (16, 26) → (26, 15)."""
    state = fresh(backend, C.FINE, [[0.52, 0.53]])
    step(backend, state, [[0.52, 0.53]], points=[[[0.52, 1.55, 0.3]]])  # world cell (5, 15)
    kw = {"agent_xy": f32([[0.52, 0.53]]), "foot_z": f32([0.0])}
    # yaw 0: i ↦ x = 0.52 + (i − 15.5)·0.1 ∈ [0.5, 0.6) at i = 16; j ↦ y = 0.53 + (j − 15.5)·0.1 ∈ [1.5, 1.6) at j = 26.
    at0 = backend.belief_view(state, yaw=f32([0.0]), **kw)[0, 2]
    # yaw π/2: i ↦ y = 0.53 + (i − 15.5)·0.1 → i = 26; j ↦ x = 0.52 − (j − 15.5)·0.1 ∈ [0.5, 0.6) at j = 15.
    at90 = backend.belief_view(state, yaw=f32([math.pi / 2]), **kw)[0, 2]
    assert at0[16, 26] == 1 and at0.sum() == 1
    assert at90[26, 15] == 1 and at90.sum() == 1
    # yaw π: the point is on the right (j small): j ↦ y = 0.53 − (j − 15.5)·0.1 → j = 5; i ↦ x = 0.52 − (i − 15.5)·0.1 → i = 15.
    at180 = backend.belief_view(state, yaw=f32([math.pi]), **kw)[0, 2]
    assert at180[15, 5] == 1 and at180.sum() == 1


def test_sigma_of_repeated_heights_vanishes(backend):
    """σ̂ of k identical heights follows sqrt((1 + k + k·d²))/(1 + k) (prior included) and → 0 as k grows."""
    scale = C.BeliefScale(resolution=0.1, decay=1.0, diffusion=0.0)
    z, zt = 1.7, 0.2
    sigmas = []
    for k in (1, 10, 100, 1000):
        # Agent and points at (0.03, 0.03): world cell (0, 0), which view cell (16, 16) reads
        # (its centre is at 0.03 + 0.05 = 0.08 m on both axes).
        state = fresh(backend, scale, [[0.03, 0.03]])
        step(backend, state, [[0.03, 0.03]], points=np.tile(f32([0.03, 0.03, z]), (1, k, 1)))
        out = backend.belief_view(state, agent_xy=f32([[0.03, 0.03]]), yaw=f32([0.0]), foot_z=f32([zt]))
        d = float(np.float32(z)) - float(np.float32(zt))
        mu, sigma = out[0, 0, 16, 16], out[0, 1, 16, 16]
        np.testing.assert_allclose(mu, k * d / (1 + k), rtol=1e-5)
        np.testing.assert_allclose(sigma, math.sqrt(1 + k + k * d * d) / (1 + k), rtol=1e-4)
        sigmas.append(float(sigma))
    assert sigmas == sorted(sigmas, reverse=True) and sigmas[-1] < 0.06


def test_view_outside_the_stored_grid_reads_the_prior(backend):
    """Viewing far from where the grid was centred reads empty cells, not wrapped-around ones."""
    state = fresh(backend, TINY, [[0.25, 0.25]])
    step(backend, state, [[0.25, 0.25]], points=[[[0.3, 0.3, 1.0]]])
    out = backend.belief_view(state, agent_xy=f32([[30.0, 30.0]]), yaw=f32([0.4]), foot_z=f32([0.0]))
    np.testing.assert_array_equal(out[0, 1], np.ones((4, 4), np.float32))
    assert (out[0, [0, 2, 3, 4]] == 0).all()


def test_zero_environments(backend):
    """N = 0 is valid for reset, update and view (an empty batch)."""
    state = backend.belief_init(0, C.COARSE)
    e2 = np.zeros((0, 2), np.float32)
    backend.belief_reset(state, np.zeros(0, bool), e2)
    backend.belief_update(
        state,
        agent_xy=e2,
        points=np.zeros((0, 5, 3), np.float32),
        point_mask=np.zeros((0, 5), bool),
        **no_goals(0),
    )
    out = backend.belief_view(state, agent_xy=e2, yaw=np.zeros(0, np.float32), foot_z=np.zeros(0, np.float32))
    assert out.shape == (0, 5, 32, 32) and out.dtype == np.float32


def test_out_argument_is_filled(backend):
    """belief_view(out=...) writes into and returns the given array."""
    state = fresh(backend, TINY, [[0.25, 0.25]])
    buf = np.full((1, 5, 4, 4), np.nan, np.float32)
    got = backend.belief_view(state, agent_xy=f32([[0.25, 0.25]]), yaw=f32([0.0]), foot_z=f32([0.0]), out=buf)
    assert got is buf and not np.isnan(buf).any()


def test_exposure_matches_the_spec_formula():
    """The foot-relative exposure equals the §8 formula written directly, on random statistics."""
    rng = np.random.default_rng(0)
    z = rng.normal(0.5, 0.8, size=(3, 20))
    w = rng.uniform(0, 1, size=(3, 20))
    stats = np.stack([w.sum(1), (w * z).sum(1), (w * z * z).sum(1), [1.0, 0, 2], [0, 3.0, 0]], axis=1)
    zt = np.array([0.1, -0.4, 1.2])
    got = belief.exposure(stats, zt)
    n, s1, s2 = stats[:, 0], stats[:, 1], stats[:, 2]
    mu = (zt + s1) / (1 + n)
    var = (zt**2 + 1 + s2) / (1 + n) - mu**2
    np.testing.assert_allclose(
        got, np.stack([mu - zt, np.sqrt(var), n, stats[:, 3], stats[:, 4]], 1), rtol=1e-12
    )


# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("op", "bad", "match"),
    [
        ("reset", {"mask": np.ones(2, np.int32)}, "mask must have dtype bool"),
        (
            "reset",
            {"agent_xy": np.zeros((3, 2), np.float32)},
            r"agent_xy must have shape \(N, 2\) with N = 2",
        ),
        ("update", {"points": np.zeros((2, 4, 2), np.float32)}, r"points must have shape \(N, P, 3\)"),
        ("update", {"point_mask": np.ones((2, 5), bool)}, r"point_mask must have shape \(N, P\) with P = 4"),
        ("update", {"agent_xy": np.zeros((2, 2), np.float64)}, "agent_xy must have dtype float32"),
        (
            "update",
            {"goal_points": np.full((2, 1, 3), np.nan, np.float32), "goal_mask": np.ones((2, 1), bool)},
            "goal_points must be free of NaN",
        ),
        ("update", {"goal_mask": [[True]] * 2}, "goal_mask must be a numpy.ndarray"),
        ("view", {"yaw": np.zeros((2, 1), np.float32)}, r"yaw must have shape \(N,\)"),
        ("view", {"foot_z": np.array([0, np.inf], np.float32)}, "foot_z must be finite"),
        ("view", {"out": np.zeros((2, 5, 32, 32), np.float32)}, r"out must have shape \(2, 5, 4, 4\)"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(backend, op, bad, match):
    """Bad shapes, dtypes and values raise TypeError/ValueError whose message names the argument."""
    state = fresh(backend, TINY, [[0.0, 0.0], [1.0, 1.0]])
    xy = np.zeros((2, 2), np.float32)
    args = {
        "reset": {"mask": np.ones(2, bool), "agent_xy": xy},
        "update": {
            "agent_xy": xy,
            "points": np.zeros((2, 4, 3), np.float32),
            "point_mask": np.ones((2, 4), bool),
            **no_goals(2),
        },
        "view": {"agent_xy": xy, "yaw": np.zeros(2, np.float32), "foot_z": np.zeros(2, np.float32)},
    }[op] | bad
    with pytest.raises((TypeError, ValueError), match=match):
        if op == "reset":
            backend.belief_reset(state, args["mask"], args["agent_xy"])
        elif op == "update":
            backend.belief_update(state, **args)
        else:
            backend.belief_view(state, **args)


def test_bad_state_raises(backend):
    """A state of the wrong type, stats shape or origin dtype is rejected, naming it."""
    state = fresh(backend, TINY, [[0.0, 0.0]])
    kw = {"agent_xy": f32([[0.0, 0.0]]), "yaw": f32([0.0]), "foot_z": f32([0.0])}
    with pytest.raises(TypeError, match=r"state must be a leap\.api\.BeliefState"):
        backend.belief_view(state.stats, **kw)
    state.origin = state.origin.astype(np.int64)
    with pytest.raises(TypeError, match=r"state\.origin must have dtype int32"):
        backend.belief_view(state, **kw)
    state.origin = state.origin.astype(np.int32)
    state.stats = np.zeros((1, 5, 9, 9), np.float32)
    with pytest.raises(ValueError, match=r"state.stats must have shape \(N, 5, 8, 8\)"):
        backend.belief_view(state, **kw)
