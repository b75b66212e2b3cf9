"""Tests of the NumPy reference raycaster (SPEC §1 column model, §7 raycast).

Hand-computed goldens through ``leap.get_backend('numpy')``, an independent brute-force float64
oracle (every column as an AABB) on random small terrains, the coarse accelerator's
conservativeness, argument validation at the API, and a level D435 camera over flat ground.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import leap
from leap import constants as C
from leap.api import Scene
from leap.backends.numpy import raycast as rc
from leap.camera import D435

# ------------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------------
R_GOLD = 0.5
"""Resolution of the golden tile [m]: 8 × 4 cells = 4 m × 2 m."""


@pytest.fixture(scope="module")
def backend():
    return leap.get_backend("numpy")


@pytest.fixture(scope="module")
def golden_scene(backend):
    """Tile 0: ground at 0 with one column ix = 5 (x ∈ [2.5, 3]) of height 1 across all rows.
    Tile 1: everything at −5 (a deep pit), to check per-environment tile selection."""
    h = np.zeros((2, 4, 8), np.float32)
    h[0, :, 5] = 1.0
    h[1] = -5.0
    return backend.scene(h, resolution=R_GOLD)


def _yaw(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _cast(
    backend, scene, origin, direction, *, goal=(0.0, 0.0, 0.0, 0.0), max_range=10.0, tile=0, rotation=None
):
    """One ray of one environment: returns (range, goal_hit) as Python scalars."""
    rot = np.eye(3) if rotation is None else rotation
    ranges, hit = backend.raycast(
        scene,
        np.array([tile], np.int64),
        np.array([origin], np.float32),
        rot[None].astype(np.float32),
        _unit([direction]).astype(np.float32),
        np.array([goal], np.float32),
        max_range=max_range,
    )
    assert ranges.shape == (1, 1) and ranges.dtype == np.float32 and hit.dtype == bool
    return float(ranges[0, 0]), bool(hit[0, 0])


# ------------------------------------------------------------------------------------------------
# Hand-computed goldens (tile 0: wall faces at x = 2.5 and x = 3.0, top at z = 1)
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("origin", "direction", "expected"),
    [
        # +x at z = 0.5 from x = 0.25: the wall x = 2.5 at t = 2.25.
        ((0.25, 1.0, 0.5), (1, 0, 0), 2.25),
        # (0.6, 0, −0.8) from (2, 1, 2): over the wall at x = 2.5 (t = 5/6, z = 4/3), then the top
        # z = 1 at t = 1.25 (x = 2.75 inside the column).
        ((2.0, 1.0, 2.0), (0.6, 0, -0.8), 1.25),
        # Same direction from (0, 1, 1): reaches z = 0 ground at t = 1.25 (x = 0.75), before the column.
        ((0.0, 1.0, 1.0), (0.6, 0, -0.8), 1.25),
        # Upward ray: nothing above.
        ((0.25, 1.0, 0.5), (0.6, 0, 0.8), math.inf),
        # Origin inside the column, and exactly on its top (S is closed): range 0.
        ((2.75, 1.0, 0.5), (1, 0, 0), 0.0),
        ((2.75, 1.0, 1.0), (0, 0, 1), 0.0),
        # Origin on the ground surface z = h = 0: inside the closed solid.
        ((1.0, 1.0, 0.0), (1, 0, 0), 0.0),
        # From outside the tile below ground level: the border wall x = 0 at t = 1.
        ((-1.0, 1.0, -0.5), (1, 0, 0), 1.0),
        # From outside at x = 5 going −x: the far border x = 4 (ground 0) is passed above, then
        # the column's +x face x = 3 at t = 2; below ground, the border x = 4 at t = 1.
        ((5.0, 1.0, 0.5), (-1, 0, 0), 2.0),
        ((5.0, 1.0, -0.2), (-1, 0, 0), 1.0),
        # From outside through the tile corner (0, 0) along (2, 1, 0)/√5, through the grid corners
        # (1, 0.5) and (2, 1) above the ground, onto the column face x = 2.5 at t = 1.75·√5.
        ((-1.0, -0.5, 0.5), (2, 1, 0), 1.75 * math.sqrt(5)),
        # Outside the tile and never entering it: a miss even far below "ground".
        ((-1.0, 1.0, -3.0), (0, 1, 0), math.inf),
        # Vertical rays: onto the ground and onto the column top; vertical up: miss.
        ((1.0, 1.0, 2.0), (0, 0, -1), 2.0),
        ((2.75, 0.3, 3.0), (0, 0, -1), 2.0),
        ((1.0, 1.0, 2.0), (0, 0, 1), math.inf),
        # Vertical ray outside the tile: no terrain there.
        ((4.5, 1.0, 2.0), (0, 0, -1), math.inf),
        # Along −y from y = 3, outside the tile: enters at the border y = 2 (t = 1) straight into
        # the column ix = 5 (x = 2.75), below its top: the border wall at t = 1.
        ((2.75, 3.0, 0.5), (0, -1, 0), 1.0),
    ],
    ids=[
        "wall",
        "top",
        "ground-before-column",
        "miss-up",
        "origin-in-column",
        "origin-on-top",
        "origin-on-ground",
        "outside-border-wall",
        "outside-far-column-face",
        "outside-far-border",
        "outside-corner-entry",
        "outside-never-enters",
        "vertical-ground",
        "vertical-top",
        "vertical-up",
        "vertical-outside",
        "outside-y-border-wall",
    ],
)
def test_golden_single_ray(backend, golden_scene, origin, direction, expected):
    """A single ray's range equals the hand-computed wall / top / border / vertical / miss value."""
    t, hit = _cast(backend, golden_scene, origin, direction)
    if math.isfinite(expected):
        assert t == pytest.approx(expected, rel=1e-6, abs=1e-6)
    else:
        assert t == math.inf
    assert not hit


def test_max_range_clip_is_inclusive(backend, golden_scene):
    """The wall at t = 2.25 is returned with max_range 2.25 and +inf with max_range 2.2."""
    assert _cast(backend, golden_scene, (0.25, 1.0, 0.5), (1, 0, 0), max_range=2.25)[0] == 2.25
    assert _cast(backend, golden_scene, (0.25, 1.0, 0.5), (1, 0, 0), max_range=2.2)[0] == math.inf
    # Descending onto the top at t = 1.25: clipped away at max_range 1.2.
    assert _cast(backend, golden_scene, (2.0, 1.0, 2.0), (0.6, 0, -0.8), max_range=1.2)[0] == math.inf


def test_tile_and_rotation_select_the_world_ray(backend, golden_scene):
    """Ray p of env n uses tile[n] and rotations[n] @ directions[p] (a 90° yaw turns x into y)."""
    # Camera-frame +x turned to world +y from (2.75, −1, 0.5): enters the tile at y = 0 (t = 1)
    # straight into the column ix = 5 (tile 0), or over the −5 pit of tile 1 (miss).
    assert _cast(backend, golden_scene, (2.75, -1.0, 0.5), (1, 0, 0), rotation=_yaw(math.pi / 2))[0] == 1.0
    assert (
        _cast(backend, golden_scene, (2.75, -1.0, 0.5), (1, 0, 0), rotation=_yaw(math.pi / 2), tile=1)[0]
        == math.inf
    )
    # Tile 1 below its surface: −5.5 is inside the pit floor's solid → 0.
    assert _cast(backend, golden_scene, (1.0, 1.0, -5.5), (1, 0, 0), tile=1)[0] == 0.0


@pytest.mark.parametrize(
    ("goal", "origin", "direction", "expected_hit", "max_range"),
    [
        # In front of the wall (t_s = 1.5 − 0.5 − 0.25 = 0.75 < 2.25).
        ((1.5, 1.0, 0.5, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), True, 10.0),
        # Behind the wall (t_s = 2.75 > 2.25): occluded.
        ((3.5, 1.0, 0.5, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), False, 10.0),
        # Origin inside the sphere: t_s = 0 < 2.25.
        ((0.5, 1.0, 0.5, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), True, 10.0),
        # Radius 0 = no sphere, even with its centre on the ray.
        ((1.0, 1.0, 0.5, 0.0), (0.25, 1.0, 0.5), (1, 0, 0), False, 10.0),
        # Sphere behind the origin.
        ((-1.0, 1.0, 0.5, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), False, 10.0),
        # Upward ray, no terrain: sphere at t_s = 9 hits, at t_s = 11 is beyond max_range 10.
        ((1.0, 1.0, 9.5, 0.5), (1.0, 1.0, 0.0001), (0, 0, 1), True, 10.0),
        ((1.0, 1.0, 11.5, 0.5), (1.0, 1.0, 0.0001), (0, 0, 1), False, 10.0),
        # Max_range between the sphere (t_s = 0.75) and the wall: the bit stays, the range is +inf.
        ((1.5, 1.0, 0.5, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), True, 1.0),
        # Sphere passed at distance 0.6 > radius 0.5 (ray at z = 0.5, centre z = 1.1).
        ((1.5, 1.0, 1.1, 0.5), (0.25, 1.0, 0.5), (1, 0, 0), False, 10.0),
        # Origin inside terrain and sphere: range 0 and the tie goes to the terrain.
        ((2.75, 1.0, 0.5, 0.5), (2.75, 1.0, 0.5), (1, 0, 0), False, 10.0),
    ],
    ids=[
        "in-front",
        "behind-wall",
        "origin-inside",
        "radius-0",
        "behind-origin",
        "within-range",
        "beyond-range",
        "range-between",
        "near-miss",
        "tie-goes-to-terrain",
    ],
)
def test_goal_sphere_golden(backend, golden_scene, goal, origin, direction, expected_hit, max_range):
    """The goal bit follows t_s ≤ max_range and t_s < terrain range; ranges ignore the sphere."""
    t_no_goal, _ = _cast(backend, golden_scene, origin, direction, max_range=max_range)
    t, hit = _cast(backend, golden_scene, origin, direction, goal=goal, max_range=max_range)
    assert hit is expected_hit
    assert t == t_no_goal


def test_batch_matches_single_rays(backend, golden_scene, rng):
    """A batch of N envs × P rays equals the same rays cast one at a time (shapes (N, P))."""
    n, p = 3, 5
    origins = rng.uniform([-0.5, -0.5, 0.2], [4.5, 2.5, 2.0], (n, 3)).astype(np.float32)
    rotations = np.stack([_yaw(a) for a in rng.uniform(-np.pi, np.pi, n)]).astype(np.float32)
    directions = _unit(rng.normal(size=(p, 3))).astype(np.float32)
    goals = np.concatenate([rng.uniform(0, 3, (n, 3)), np.full((n, 1), 0.5)], 1).astype(np.float32)
    tile = np.array([0, 1, 0], np.int32)
    ranges, hit = backend.raycast(golden_scene, tile, origins, rotations, directions, goals)
    assert ranges.shape == hit.shape == (n, p)
    for i in range(n):
        for j in range(p):
            t, g = _cast(
                backend,
                golden_scene,
                origins[i],
                directions[j],
                goal=goals[i],
                tile=int(tile[i]),
                rotation=rotations[i].astype(np.float64),
            )
            np.testing.assert_allclose(ranges[i, j], t, rtol=1e-6)
            assert hit[i, j] == g


def test_out_buffers_are_filled(backend, golden_scene):
    """``out=`` receives the same ranges and bits as the allocating call."""
    args = (
        np.zeros(1, np.int64),
        np.array([[0.25, 1.0, 0.5]], np.float32),
        np.eye(3, dtype=np.float32)[None],
        np.array([[1, 0, 0], [0, 0, 1]], np.float32),
        np.array([[1.5, 1.0, 0.5, 0.5]], np.float32),
    )
    out = (np.full((1, 2), -1, np.float32), np.zeros((1, 2), bool))
    got = backend.raycast(golden_scene, *args, out=out)
    assert got[0] is out[0] and got[1] is out[1]
    np.testing.assert_array_equal(out[0], [[2.25, np.inf]])
    np.testing.assert_array_equal(out[1], [[True, False]])


# ------------------------------------------------------------------------------------------------
# Brute-force oracle
# ------------------------------------------------------------------------------------------------
_BIG = 100.0
"""Depth of a column box's bottom below the lowest terrain in the oracle [m] (stands for −∞)."""


def _oracle_ranges(
    heights: np.ndarray, r: float, o: np.ndarray, d: np.ndarray, max_range: float
) -> np.ndarray:
    """First hit of each ray on the union of column boxes [ix r,(ix+1) r]×[iy r,(iy+1) r]×[−big, h].

    Slab test of every ray against every box, float64; heights (H, W), o and d (M, 3).
    """
    n_rows, n_cols = heights.shape
    iy, ix = np.mgrid[0:n_rows, 0:n_cols]
    lo = np.stack([ix * r, iy * r, np.full(ix.shape, heights.min() - _BIG)], -1).reshape(-1, 3)
    hi = np.stack([(ix + 1) * r, (iy + 1) * r, heights.astype(np.float64)], -1).reshape(-1, 3)
    t_near = np.full((o.shape[0], lo.shape[0]), -np.inf)
    t_far = np.full((o.shape[0], lo.shape[0]), np.inf)
    for a in range(3):  # slab of axis a: lo ≤ o_a + t d_a ≤ hi
        oa, da, lo_a, hi_a = o[:, a, None], d[:, a, None], lo[None, :, a], hi[None, :, a]
        moving = da != 0
        ta, tb = (lo_a - oa) / np.where(moving, da, 1.0), (hi_a - oa) / np.where(moving, da, 1.0)
        inside = (oa >= lo_a) & (oa <= hi_a)  # decides the slab when d_a = 0
        t_near = np.maximum(t_near, np.where(moving, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf)))
        t_far = np.minimum(t_far, np.where(moving, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf)))
    t_box = np.where((t_near <= t_far) & (t_far >= 0), np.maximum(t_near, 0.0), np.inf)
    t = t_box.min(axis=1)
    return np.where(t <= max_range, t, np.inf)


def _segment_distance(p0, p1, q0, q1):
    """Distance between segments [p0, p1] (M, 1, 3) and [q0, q1] (1, E, 3), broadcast to (M, E).

    Closest points of two segments (Ericson, Real-Time Collision Detection, §5.1.9).
    """
    d1, d2, w = p1 - p0, q1 - q0, p0 - q0
    a = np.maximum((d1 * d1).sum(-1), 1e-300)
    e = (d2 * d2).sum(-1)
    f = (d2 * w).sum(-1)
    c = (d1 * w).sum(-1)
    b = (d1 * d2).sum(-1)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        u = (b * s + f) / e
    s = np.where(u < 0, np.clip(-c / a, 0, 1), np.where(u > 1, np.clip((b - c) / a, 0, 1), s))
    u = np.clip(u, 0, 1)
    diff = (p0 + s[..., None] * d1) - (q0 + u[..., None] * d2)
    return np.sqrt((diff * diff).sum(-1))


def _column_edges(heights: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """The 4 vertical and 4 top edges of every column box, as segment ends (E, 3) each."""
    n_rows, n_cols = heights.shape
    bottom = heights.min() - _BIG
    starts, ends = [], []
    for iy in range(n_rows):
        for ix in range(n_cols):
            h = float(heights[iy, ix])
            x0, x1, y0, y1 = ix * r, (ix + 1) * r, iy * r, (iy + 1) * r
            for x, y in ((x0, y0), (x1, y0), (x0, y1), (x1, y1)):
                starts.append((x, y, bottom))
                ends.append((x, y, h))
            for a, b in (
                ((x0, y0), (x1, y0)),
                ((x0, y1), (x1, y1)),
                ((x0, y0), (x0, y1)),
                ((x1, y0), (x1, y1)),
            ):
                starts.append((*a, h))
                ends.append((*b, h))
    return np.array(starts), np.array(ends)


def _grazing(heights, r, o, d, t_ref, max_range, eps=C.GRAZING_EPS) -> np.ndarray:
    """Rays passing within eps of a column edge before their first hit (§7), or whose hit lies
    within eps of max_range (the clip decides them). Shape (M,), bool."""
    q0, q1 = _column_edges(heights, r)
    t_end = np.where(np.isfinite(t_ref), t_ref, max_range)
    out = np.zeros(o.shape[0], bool)
    for s in range(0, o.shape[0], 256):
        sl = slice(s, s + 256)
        p0 = o[sl, None, :]
        p1 = (o[sl] + t_end[sl, None] * d[sl])[:, None, :]
        out[sl] = _segment_distance(p0, p1, q0[None], q1[None]).min(axis=1) < eps
    return out | (np.abs(t_ref - max_range) < eps)


def _random_terrain(rng, n_rows=9, n_cols=12) -> np.ndarray:
    """Steps of various heights (including pits below 0 and equal neighbours), float32."""
    levels = np.array([-0.7, -0.2, 0.0, 0.0, 0.1, 0.35, 0.8, 1.5], np.float32)
    h = rng.choice(levels, size=(n_rows, n_cols))
    h += np.where(rng.random((n_rows, n_cols)) < 0.3, rng.uniform(-0.05, 0.05, (n_rows, n_cols)), 0.0)
    return h.astype(np.float32)


def _random_rays(rng, n, extent, *, axis_fraction=0.25):
    """Origins in a box around the tile (many outside it) and unit directions, some axis-parallel
    or vertical (exact zeros), float32."""
    ex, ey = extent
    o = rng.uniform([-1.0, -1.0, -1.0], [ex + 1.0, ey + 1.0, 2.5], (n, 3))
    d = rng.normal(size=(n, 3))
    d[:, 2] -= 0.5  # more rays going down, where the terrain is
    k = rng.random(n) < axis_fraction
    drop = rng.integers(0, 3, n)  # zero one component ...
    d[k, drop[k]] = 0.0
    k2 = k & (rng.random(n) < 0.5)  # ... or two (axis-aligned: ±x, ±y, vertical)
    d[k2, (drop[k2] + 1) % 3] = 0.0
    return o.astype(np.float32), _unit(d).astype(np.float32)


def _compare(t, t_ref, grazing):
    """Agreement within 1e-4·(1 + t) (both +inf counts as agreement) outside the grazing rays."""
    both_inf = np.isinf(t) & np.isinf(t_ref)
    with np.errstate(invalid="ignore"):
        close = np.abs(t.astype(np.float64) - t_ref) <= 1e-4 * (1.0 + np.abs(t_ref))
    return (both_inf | close) | grazing


def test_random_terrains_match_brute_force_oracle(backend, rng):
    """On random 12 × 9 step terrains, ranges equal an AABB-slab oracle within 1e-4·(1+t), except a
    counted tiny fraction of grazing rays (within 1e-6 m of a column edge)."""
    n_env, n_dir, r, max_range = 24, 32, 0.2, 3.0
    total = grazing_total = hits = 0
    for _ in range(3):
        heights = np.stack([_random_terrain(rng) for _ in range(2)])
        scene = backend.scene(heights, resolution=r)
        tile = rng.integers(0, 2, n_env)
        origins, _ = _random_rays(rng, n_env, scene.extent)
        rotations = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n_env)])
        rotations *= np.sign(np.linalg.det(rotations))[:, None, None]  # proper rotations
        _, directions = _random_rays(rng, n_dir, scene.extent)
        ranges, _ = backend.raycast(
            scene,
            tile,
            origins,
            rotations.astype(np.float32),
            directions,
            np.zeros((n_env, 4), np.float32),
            max_range=max_range,
        )
        o = np.repeat(origins.astype(np.float64), n_dir, 0)
        d = np.einsum(
            "nij,pj->npi", rotations.astype(np.float32).astype(np.float64), directions.astype(np.float64)
        ).reshape(-1, 3)
        t = ranges.reshape(-1)
        for k in range(2):
            sel = np.repeat(tile == k, n_dir)
            t_ref = _oracle_ranges(heights[k], r, o[sel], d[sel], max_range)
            graze = _grazing(heights[k], r, o[sel], d[sel], t_ref, max_range)
            ok = _compare(t[sel], t_ref, graze)
            assert ok.all(), f"{(~ok).sum()} rays disagree: got {t[sel][~ok]}, oracle {t_ref[~ok]}"
            total += sel.sum()
            grazing_total += graze.sum()
            hits += np.isfinite(t_ref).sum()
    assert grazing_total <= 0.001 * total, f"{grazing_total} of {total} random rays graze an edge"
    assert 0.2 * total < hits < 0.95 * total  # the sample exercises both hits and misses


def test_oracle_grazing_criterion_flags_edge_rays(backend, rng):
    """Rays aimed exactly at column top corners are flagged as grazing; the rest of the rays agree.

    This keeps the grazing exemption honest: it is a measured, named set, not a free pass."""
    r, max_range = 0.2, 5.0
    heights = _random_terrain(rng)
    scene = backend.scene(heights[None], resolution=r)
    corners_ix = rng.integers(1, 12, 40)
    corners_iy = rng.integers(1, 9, 40)
    targets = np.stack(
        [
            corners_ix * r,
            corners_iy * r,
            np.maximum.reduce(
                [heights[corners_iy - a, corners_ix - b] for a in (0, 1) for b in (0, 1)]
            ).astype(np.float64),
        ],
        -1,
    )
    origins = np.array([1.2, 0.9, 4.0]) + rng.normal(scale=0.3, size=(40, 3))
    d = _unit(targets - origins).astype(np.float32)
    ranges, _ = backend.raycast(
        scene,
        np.zeros(40, np.int64),
        origins.astype(np.float32),
        np.broadcast_to(np.eye(3, dtype=np.float32), (40, 3, 3)).copy(),
        d,
        np.zeros((40, 4), np.float32),
        max_range=max_range,
    )
    # Each env casts every direction; keep the ray of its own target (the diagonal).
    t = np.diagonal(ranges).copy()
    o64, d64 = origins.astype(np.float32).astype(np.float64), d.astype(np.float64)
    t_ref = _oracle_ranges(heights, r, o64, d64, max_range)
    graze = _grazing(heights, r, o64, d64, t_ref, max_range)
    reaches_target = np.abs(t_ref - np.linalg.norm(targets - o64, axis=1)) < 1e-5  # not occluded
    assert reaches_target.sum() >= 20
    assert graze[reaches_target].all()
    assert _compare(t, t_ref, graze).all()


def test_random_goal_bits_match_oracle(backend, rng):
    """Goal bits equal an independent quadratic-formula oracle except at near-ties (|t_s − t| or
    |t_s − max_range| < 1e-6 m, or tangent rays), and never depend on ranges' sphere exclusion."""
    r, max_range, n_env, n_dir = 0.2, 3.0, 30, 40
    heights = _random_terrain(rng)[None]
    scene = backend.scene(heights, resolution=r)
    origins, _ = _random_rays(rng, n_env, scene.extent)
    _, directions = _random_rays(rng, n_dir, scene.extent)
    goals = np.concatenate(
        [rng.uniform([0, 0, 0], [2.4, 1.8, 2.0], (n_env, 3)), rng.choice([0.0, 0.3, 0.5, 1.0], (n_env, 1))], 1
    ).astype(np.float32)
    eye = np.broadcast_to(np.eye(3, dtype=np.float32), (n_env, 3, 3)).copy()
    tile = np.zeros(n_env, np.int64)
    ranges, hit = backend.raycast(scene, tile, origins, eye, directions, goals, max_range=max_range)
    ranges_no_goal, _ = backend.raycast(
        scene, tile, origins, eye, directions, np.zeros_like(goals), max_range=max_range
    )
    np.testing.assert_array_equal(ranges, ranges_no_goal)

    o = np.repeat(origins.astype(np.float64), n_dir, 0)
    d = np.tile(directions.astype(np.float64), (n_env, 1))
    g = np.repeat(goals.astype(np.float64), n_dir, 0)
    # |o + t d − c|² = ρ²: A t² + B t + C = 0
    oc = o - g[:, :3]
    qa, qb, qc = (d * d).sum(1), 2 * (d * oc).sum(1), (oc * oc).sum(1) - g[:, 3] ** 2
    disc = qb * qb - 4 * qa * qc
    roots = np.stack(
        [(-qb - np.sqrt(np.maximum(disc, 0))) / (2 * qa), (-qb + np.sqrt(np.maximum(disc, 0))) / (2 * qa)]
    )
    t_s = np.where(qc <= 0, 0.0, np.where((disc >= 0) & (roots[0] >= 0), roots[0], np.inf))
    t_s = np.where(g[:, 3] > 0, t_s, np.inf)
    t = ranges.reshape(-1).astype(np.float64)
    expected = (t_s <= max_range) & (t_s < t)
    with np.errstate(invalid="ignore"):  # inf − inf
        ambiguous = (
            (np.abs(t_s - t) < 1e-6 * (1 + t_s)) | (np.abs(t_s - max_range) < 1e-6) | (np.abs(disc) < 1e-9)
        )
    ambiguous &= g[:, 3] > 0
    assert (hit.reshape(-1) == expected)[~ambiguous].all()
    assert ambiguous.mean() < 0.01
    assert 10 < expected.sum() < expected.size - 10  # both outcomes occur


# ------------------------------------------------------------------------------------------------
# Coarse acceleration
# ------------------------------------------------------------------------------------------------
def test_build_accel_is_a_max_pool_with_partial_blocks():
    """coarse_max has shape (T, ceil(H/B), ceil(W/B)) and holds block maxima incl. border blocks."""
    h = np.arange(2 * 5 * 7, dtype=np.float32).reshape(2, 5, 7)
    accel = rc.build_accel(h, 0.1, block=3)
    assert accel["coarse_block"] == 3
    cm = accel["coarse_max"]
    assert cm.shape == (2, 2, 3) and cm.dtype == np.float32
    # Partial corner block (by = 1, bx = 2) holds cells iy ∈ {3, 4}, ix = 6: max h[1, 4, 6].
    assert cm[1, 1, 2] == h[1, 4, 6]
    assert cm[0, 0, 0] == h[0, 2, 2]
    assert rc.build_accel(h, 0.1, block=8)["coarse_max"].shape == (2, 1, 1)  # B > H, W: one block


@pytest.mark.parametrize("block", [1, 3, rc.COARSE_BLOCK, 64])
def test_coarse_accel_does_not_change_output(rng, block):
    """Accelerated and plain walks return bit-identical ranges and goal bits (§7 conservative)."""
    r, n_env, n_dir = 0.05, 16, 64
    heights = np.stack([np.kron(_random_terrain(rng, 6, 8), np.ones((5, 5), np.float32)) for _ in range(2)])
    accel = rc.build_accel(heights, r, block=block)
    extent = (heights.shape[2] * r, heights.shape[1] * r)
    origins, _ = _random_rays(rng, n_env, extent)
    origins[:, 2] += 1.0  # well above most blocks, so many are skipped
    _, directions = _random_rays(rng, n_dir, extent)
    goals = np.concatenate([rng.uniform(0, 2, (n_env, 3)), np.full((n_env, 1), 0.5)], 1).astype(np.float32)
    args = (
        heights,
        accel,
        r,
        rng.integers(0, 2, n_env),
        origins,
        np.broadcast_to(np.eye(3, dtype=np.float32), (n_env, 3, 3)),
        directions,
        goals,
        5.0,
    )
    fast = rc.raycast(*args, use_accel=True)
    plain = rc.raycast(*args, use_accel=False)
    np.testing.assert_array_equal(fast[0], plain[0])
    np.testing.assert_array_equal(fast[1], plain[1])
    assert np.isfinite(plain[0]).any() and np.isinf(plain[0]).any()


@pytest.mark.parametrize("block", [2, 3, 5])
def test_coarse_accel_identical_on_tie_rays(rng, block):
    """Bit-identical output also for rays full of exact ties: origins on grid lines (some on the
    tile border), heights equal to ray heights, directions of small integer ratios that pass
    through grid and block corners (where the walk's y-before-x tie rule decides)."""
    r, n_env = 0.05, 24
    heights = np.stack([np.kron(_random_terrain(rng, 6, 8), np.ones((5, 5), np.float32)) for _ in range(2)])
    heights[heights > 0.5] = 0.5  # many columns exactly at the ray heights below
    accel = rc.build_accel(heights, r, block=block)
    origins = (rng.integers(-10, 51, (n_env, 3)) * r).astype(np.float32)
    origins[:, 2] = rng.choice([0.0, 0.25, 0.5, 0.75], n_env)
    # On the far borders x = W·r, y = H·r (closed tile), and outside at a distance that makes the
    # diagonal directions enter the tile through grid corners.
    origins[:4, :2] = [[2.0, 0.5], [0.75, 1.5], [-0.3, 0.8], [2.3, 1.4]]
    ints = np.array(
        [(a, b, c) for a in range(-2, 3) for b in range(-2, 3) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)],
        np.float64,
    )
    directions = _unit(ints).astype(np.float32)
    args = (
        heights,
        accel,
        r,
        rng.integers(0, 2, n_env),
        origins,
        np.broadcast_to(np.eye(3, dtype=np.float32), (n_env, 3, 3)),
        directions,
        np.zeros((n_env, 4), np.float32),
        2.0,
    )
    fast, plain = rc.raycast(*args, use_accel=True), rc.raycast(*args, use_accel=False)
    np.testing.assert_array_equal(fast[0], plain[0])


def test_coarse_accel_is_used(rng):
    """A (deliberately wrong) coarse grid that under-states heights changes the output: the
    equality above is not vacuous."""
    h = np.zeros((1, 16, 16), np.float32)
    h[0, :, 8:12] = 1.0  # a wall inside block (bx = 1) for B = 8
    accel = rc.build_accel(h, 0.1, block=8)
    rays = (
        0.1,
        np.zeros(1, np.int64),
        np.array([[0.05, 0.8, 0.5]], np.float32),
        np.eye(3, dtype=np.float32)[None],
        np.array([[1, 0, 0]], np.float32),
        np.zeros((1, 4), np.float32),
        10.0,
    )
    wrong = {**accel, "coarse_max": np.zeros_like(accel["coarse_max"])}
    assert rc.raycast(h, accel, *rays)[0][0, 0] == pytest.approx(0.75)
    assert rc.raycast(h, accel, *rays, use_accel=False)[0][0, 0] == pytest.approx(0.75)
    assert rc.raycast(h, wrong, *rays)[0][0, 0] == math.inf


# ------------------------------------------------------------------------------------------------
# Validation at the API (leap.api.Backend.raycast)
# ------------------------------------------------------------------------------------------------
def _good_args():
    return dict(
        tile=np.zeros(2, np.int64),
        origins=np.zeros((2, 3), np.float32),
        rotations=np.broadcast_to(np.eye(3, dtype=np.float32), (2, 3, 3)).copy(),
        directions=np.array([[1, 0, 0], [0, 0, -1]], np.float32),
        goals=np.zeros((2, 4), np.float32),
    )


@pytest.mark.parametrize(
    ("name", "value", "error"),
    [
        ("origins", np.zeros((2, 3), np.float64), TypeError),
        ("origins", np.zeros((2, 2), np.float32), ValueError),
        ("rotations", np.zeros((3, 3, 3), np.float32), ValueError),
        ("directions", np.array([[2, 0, 0]], np.float32), ValueError),
        ("directions", np.array([[np.nan, 0, 0]], np.float32), ValueError),
        ("tile", np.array([0, 2], np.int64), ValueError),
        ("tile", np.array([0, -1], np.int64), ValueError),
        ("tile", np.zeros(2, np.float32), TypeError),
        ("goals", np.array([[0, 0, 0, -1.0]] * 2, np.float32), ValueError),
        ("goals", np.zeros((2, 3), np.float32), ValueError),
    ],
)
def test_bad_arguments_raise_naming_the_argument(backend, golden_scene, name, value, error):
    """Wrong dtype, shape, non-unit/non-finite directions, out-of-range tiles or radii are refused."""
    args = _good_args() | {name: value}
    with pytest.raises(error, match=name):
        backend.raycast(golden_scene, **args)


def test_foreign_scene_and_bad_max_range_are_refused(backend, golden_scene):
    """A scene from another backend (or not a Scene) and a non-positive max_range raise."""
    foreign = Scene(heights=golden_scene.heights, resolution=R_GOLD, backend="taichi")
    with pytest.raises(TypeError, match="scene"):
        backend.raycast(foreign, **_good_args())
    with pytest.raises(TypeError, match="scene"):
        backend.raycast(golden_scene.heights, **_good_args())
    with pytest.raises(ValueError, match="max_range"):
        backend.raycast(golden_scene, **_good_args(), max_range=0.0)


# ------------------------------------------------------------------------------------------------
# Camera-level sanity
# ------------------------------------------------------------------------------------------------
def test_level_d435_over_flat_ground(backend):
    """A level D435 0.4 m above flat ground sees the ground below the horizon (z-depth = the
    analytic plane intersection, up to the 10 m clip) and +inf on and above it."""
    r, ground = 0.1, 0.25
    heights = np.full((1, 240, 240), ground, np.float32)  # 24 m × 24 m: every ≤ 10 m hit is inside
    scene = backend.scene(heights, resolution=r)
    origin = np.array([[12.0, 12.0, ground + 0.4]], np.float32)
    rotation = _yaw(0.7)[None].astype(np.float32)  # level: yaw only
    dirs = D435.directions()
    ranges, hit = backend.raycast(
        scene,
        np.zeros(1, np.int64),
        origin,
        rotation,
        dirs,
        np.zeros((1, 4), np.float32),
        max_range=D435.max_range,
    )
    image = ranges.reshape(D435.height, D435.width)
    assert not hit.any()
    # Rows 0..57 look at or above the horizon (camera-frame d_z ≥ 0): nothing within range.
    assert np.isinf(image[: D435.height // 2]).all()
    # Below the horizon: t = 0.4 / (−d_z) if ≤ 10 m, z-depth = t · d_x.
    d = dirs.astype(np.float64)
    with np.errstate(divide="ignore"):
        t_plane = np.where(d[:, 2] < 0, 0.4 / -d[:, 2], np.inf)
    expected = np.where(t_plane <= D435.max_range, t_plane, np.inf)
    np.testing.assert_allclose(ranges[0], expected, rtol=1e-5)
    zdepth = ranges[0] * D435.zdepth_factor()
    finite = np.isfinite(expected)
    assert finite[D435.width * (D435.height - 1) :].all()  # the bottom row sees the ground
    np.testing.assert_allclose(zdepth[finite], 0.4 * d[finite, 0] / -d[finite, 2], rtol=1e-5)
