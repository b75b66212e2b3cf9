"""Belief-map conformance (§8): multi-step sequences of reset / update / view against the reference.

Agents move (so grids scroll by several cells), one teleports farther than the grid, one is reset
mid-sequence; points fall inside and outside the grid, some masked, some non-finite. After every
update the stored statistics and origins are compared; after every view the five channels, with
view cells whose centre sits on a cell boundary up to float32 rounding marked ambiguous.
World positions of agents and points are kept ≥ 5 % of a cell from cell boundaries
(:func:`conformance.inputs.off_boundary`), so which cell they fall in is not a matter of rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conformance import harness, inputs
from conformance.harness import assert_matches, check_kind, to_device, to_numpy
from conformance.tolerances import tolerance
from leap import constants as C

SCALES = {"fine": C.FINE, "coarse": C.COARSE}
STATS = ("n", "s1", "s2", "goal", "visits")
VIEW = ("mu", "sigma", "n_hits", "n_goal", "n_visits")


def ambiguous_view_cells(agent_xy: np.ndarray, yaw: np.ndarray, scale: C.BeliefScale) -> np.ndarray:
    """View cells whose centre is within the ('belief_view', 'floor_band') of a cell boundary, (N, V, V) bool.

    Centres are computed here in float64, independently of the reference:
    agent_xy + R(ψ)·((i − (V−1)/2)·r, (j − (V−1)/2)·r).
    """
    band = tolerance("belief_view", "floor_band").rtol
    v, r = scale.view, scale.resolution
    off = (np.arange(v) - (v - 1) / 2) * r
    a, b = off[None, :, None], off[None, None, :]
    c, s = np.cos(yaw.astype(np.float64))[:, None, None], np.sin(yaw.astype(np.float64))[:, None, None]
    xy = agent_xy.astype(np.float64)
    u = (xy[:, 0, None, None] + c * a - s * b) / r
    w = (xy[:, 1, None, None] + s * a + c * b) / r
    near = lambda q: np.abs(q - np.round(q)) <= band * (1 + np.abs(q))  # noqa: E731
    return near(u) | near(w)


def make_sequence(
    key: str,
    scale: C.BeliefScale,
    *,
    num_envs: int = 3,
    steps: int = 6,
    points: int = 256,
    goal_points: int = 12,
) -> list[dict[str, np.ndarray]]:
    """Random steps: per step the reset mask (or None), update arguments, and view arguments."""
    rng = harness.rng_for("belief", key)
    r, L = scale.resolution, scale.grid
    pos = rng.uniform(-8.0, 20.0, size=(num_envs, 2))
    heading = rng.uniform(-math.pi, math.pi, size=num_envs)
    goal_xy = pos + rng.uniform(-0.3, 0.3, size=(num_envs, 2)) * L * r
    seq = []
    for k in range(steps):
        speed = rng.uniform(0.5, 3.0, size=num_envs) * r  # 0.5–3 cells per step
        heading += rng.normal(0, 0.4, size=num_envs)
        pos = pos + speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        reset = None
        if k == 3:
            pos[0] += 5 * L * r  # env 0 teleports: grid cleared
        if k == 4:
            reset = np.arange(num_envs) == 1  # env 1 is reset mid-sequence
        agent = inputs.off_boundary(rng, pos, r)
        # Terrain points in a square 3 cells wider than the grid on each side (some fall outside).
        half = (L / 2 + 3) * r
        pxy = inputs.off_boundary(
            rng, agent[:, None, :] + rng.uniform(-half, half, size=(num_envs, points, 2)), r
        )
        pz = inputs.terrain_z(pxy.astype(np.float64)) + rng.normal(0, 0.02, size=(num_envs, points))
        pts = np.concatenate([pxy, pz[..., None]], -1).astype(np.float32)
        mask = rng.random((num_envs, points)) < 0.85
        pts[~mask & (rng.random((num_envs, points)) < 0.5)] = np.inf  # misses: masked and non-finite
        pts[:, 0, 2] = np.inf  # a real-but-broken hit: dropped
        mask[:, 0] = True
        gxy = inputs.off_boundary(
            rng, goal_xy[:, None, :] + rng.normal(0, 0.3, size=(num_envs, goal_points, 2)), r
        )
        gz = np.full((num_envs, goal_points, 1), 1.5, np.float32)
        gmask = rng.random((num_envs, goal_points)) < 0.7
        gmask[2] = False  # env 2 never sees the goal
        yaw = rng.uniform(-math.pi, math.pi, size=num_envs).astype(np.float32)
        foot = (inputs.terrain_z(agent.astype(np.float64)) + rng.normal(0, 0.05, size=num_envs)).astype(
            np.float32
        )
        seq.append(
            {
                "reset": reset,
                "agent_xy": agent,
                "points": pts,
                "point_mask": mask,
                "goal_points": np.concatenate([gxy, gz], -1).astype(np.float32),
                "goal_mask": gmask,
                "yaw": yaw,
                "foot_z": foot,
            }
        )
    return seq


def run_sequence(backend, device, scale, seq):
    """Run reset / update / view steps; return per step (stats, origin, view) as NumPy copies."""
    n = len(seq[0]["agent_xy"])
    like = None if device == "numpy" else to_device(np.zeros(1, np.float32), device)
    state = backend.belief_init(n, scale, like=like)
    check_kind("state.stats", state.stats, device, dtype="float32", shape=(n, 5, scale.grid, scale.grid))
    check_kind("state.origin", state.origin, device, dtype="int32", shape=(n, 2))
    backend.belief_reset(state, to_device(np.ones(n, bool), device), to_device(seq[0]["agent_xy"], device))
    out = []
    for st in seq:
        dev = {k: to_device(v, device) for k, v in st.items() if v is not None}
        if st["reset"] is not None:
            backend.belief_reset(state, dev["reset"], dev["agent_xy"])
        backend.belief_update(
            state,
            agent_xy=dev["agent_xy"],
            points=dev["points"],
            point_mask=dev["point_mask"],
            goal_points=dev["goal_points"],
            goal_mask=dev["goal_mask"],
        )
        check_kind("state.stats", state.stats, device, dtype="float32", shape=(n, 5, scale.grid, scale.grid))
        check_kind("state.origin", state.origin, device, dtype="int32", shape=(n, 2))
        view = backend.belief_view(state, agent_xy=dev["agent_xy"], yaw=dev["yaw"], foot_z=dev["foot_z"])
        check_kind("view", view, device, dtype="float32", shape=(n, 5, scale.view, scale.view))
        out.append((to_numpy(state.stats).copy(), to_numpy(state.origin).copy(), to_numpy(view).copy()))
    return out


def compare_steps(cand, ref, seq, scale, context):
    for k, ((cs, co, cv), (rs, ro, rv)) in enumerate(zip(cand, ref, strict=True)):
        where = f"{context}, step {k}"
        assert_matches("belief", "origin", co, ro, context=where)
        for c, name in enumerate(STATS):
            assert_matches("belief", name, cs[:, c], rs[:, c], context=where)
        amb = ambiguous_view_cells(seq[k]["agent_xy"], seq[k]["yaw"], scale)
        for c, name in enumerate(VIEW):
            assert_matches("belief_view", name, cv[:, c], rv[:, c], ambiguous=amb, context=where)


@pytest.mark.parametrize("scale_name", list(SCALES))
def test_random_sequences(backend, device, reference, scale_name):
    """Six steps of moving agents (scrolls, a teleport, a partial reset) with views: stats and views match."""
    scale = SCALES[scale_name]
    seq = harness.cached(("belief-seq", scale_name), lambda: make_sequence(scale_name, scale))
    ref = harness.cached(("belief-ref", scale_name), lambda: run_sequence(reference, "numpy", scale, seq))
    assert any(r[0][:, 0].sum() > 0 for r in ref) and any(r[0][:, 3].sum() > 0 for r in ref)
    cand = run_sequence(backend, device, scale, seq)
    compare_steps(cand, ref, seq, scale, f"{scale_name} sequence")


# Dyadic numbers (r = 0.5 m, α = 0.5, λ = 1/8, positions on a 1/8 m grid) make float32 exact, so
# here no cell is ambiguous: view-cell centres and points lying exactly on cell boundaries must be
# floored the same way (ties to the cell above, §8 floor(x + 0.5)) by every backend.
DYADIC = C.BeliefScale(resolution=0.5, decay=0.5, diffusion=0.125, grid=8, view=4)


def test_exact_ties_on_cell_boundaries(backend, device, reference):
    """Agents at cell centres (view centres on boundaries) and points on boundaries: no ambiguity allowed."""
    f = np.float32
    seq = []
    for k, agent in enumerate([(0.25, 0.25), (0.75, -0.25), (1.75, 0.75)]):
        pts = np.array(
            [
                [
                    [0.0, 0.0, 1.0],
                    [0.5, 0.25, 2.0],
                    [-0.5, 1.0, -1.0],
                    [1.0, 1.5, 0.5],
                    [2.0 + 0.125 * k, -0.5, 0.25],
                    [-1.5, -1.75, 3.0],
                ]
            ],
            f,
        )
        seq.append(
            {
                "reset": None,
                "agent_xy": np.array([agent], f),
                "points": pts,
                "point_mask": np.ones((1, 6), bool),
                "goal_points": np.array([[[0.5, 0.5, 1.0]]], f),
                "goal_mask": np.ones((1, 1), bool),
                "yaw": np.zeros(1, f),
                "foot_z": np.array([0.125 * k], f),
            }
        )
    ref = run_sequence(reference, "numpy", DYADIC, seq)
    cand = run_sequence(backend, device, DYADIC, seq)
    for k, ((cs, co, cv), (rs, ro, rv)) in enumerate(zip(cand, ref, strict=True)):
        assert_matches("belief", "origin", co, ro, context=f"ties, step {k}")
        for c, name in enumerate(STATS):
            assert_matches("belief", name, cs[:, c], rs[:, c], context=f"ties, step {k}")
        for c, name in enumerate(VIEW):
            assert_matches("belief_view", name, cv[:, c], rv[:, c], context=f"ties, step {k}")


@pytest.mark.parametrize(("num_envs", "points", "goals"), [(2, 0, 0), (2, 7, 3), (0, 4, 2)])
def test_empty_inputs(backend, device, reference, num_envs, points, goals):
    """No points, all points masked out or outside the grid, no goals, N = 0: same statistics and views."""
    rng = harness.rng_for("belief", "empty", num_envs, points, goals)
    f = np.float32
    agent = inputs.off_boundary(rng, rng.uniform(-3, 3, size=(num_envs, 2)), C.FINE.resolution)
    pts = np.concatenate([agent[:, None, :] + f(10.0), np.zeros((num_envs, 1, 1), f) + f(0.5)], -1)
    pts = np.broadcast_to(pts, (num_envs, points, 3)).astype(f)  # all 10 m away: outside the grid
    mask = np.zeros((num_envs, points), bool)
    mask[:, : points // 2] = True  # half masked out, half outside
    seq = [
        {
            "reset": None,
            "agent_xy": agent,
            "points": pts,
            "point_mask": mask,
            "goal_points": np.zeros((num_envs, goals, 3), f),
            "goal_mask": np.zeros((num_envs, goals), bool),
            "yaw": np.zeros(num_envs, f),
            "foot_z": np.zeros(num_envs, f),
        }
    ] * 2
    ref = run_sequence(reference, "numpy", C.FINE, seq)
    cand = run_sequence(backend, device, C.FINE, seq)
    compare_steps(cand, ref, seq, C.FINE, f"empty inputs N={num_envs} P={points} Q={goals}")
    if num_envs:
        assert ref[-1][0][:, :4].sum() == 0, "only visits should be recorded"


def test_view_out_buffer(backend, device, reference):
    """belief_view(out=...) fills and returns the given buffer with the same values."""
    seq = harness.cached(("belief-seq", "fine"), lambda: make_sequence("fine", C.FINE))
    st = seq[0]
    n = len(st["agent_xy"])
    like = None if device == "numpy" else to_device(np.zeros(1, np.float32), device)
    state = backend.belief_init(n, C.FINE, like=like)
    d = {k: to_device(v, device) for k, v in st.items() if v is not None}
    backend.belief_reset(state, to_device(np.ones(n, bool), device), d["agent_xy"])
    backend.belief_update(
        state,
        agent_xy=d["agent_xy"],
        points=d["points"],
        point_mask=d["point_mask"],
        goal_points=d["goal_points"],
        goal_mask=d["goal_mask"],
    )
    plain = to_numpy(backend.belief_view(state, agent_xy=d["agent_xy"], yaw=d["yaw"], foot_z=d["foot_z"]))
    buf = to_device(np.full((n, 5, 32, 32), np.nan, np.float32), device)
    got = backend.belief_view(state, agent_xy=d["agent_xy"], yaw=d["yaw"], foot_z=d["foot_z"], out=buf)
    assert got is buf, "belief_view(out=...) must return the given buffer"
    np.testing.assert_array_equal(to_numpy(buf), plain)
