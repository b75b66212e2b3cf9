"""Raycast on the Taichi backend (§1, §7): hand-computed ranges, goal bits, acceleration invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap.backends.taichi import RaycastAccel, TaichiBackend

# A 4 × 6 tile at r = 1 m: flat ground h = 0 with a 2 m wall filling column ix = 4 (x ∈ [4, 5]).
WALL = np.zeros((4, 6), np.float32)
WALL[:, 4] = 2.0
S2 = math.sqrt(2.0)

ACCELS = [
    RaycastAccel(mip_blocks=()),
    RaycastAccel(mip_blocks=(2,)),
    RaycastAccel(mip_blocks=(2, 4)),
    RaycastAccel(mip_blocks=(), dt_levels=3),
    RaycastAccel(mip_blocks=(2,), dt_levels=2),
]


@pytest.mark.parametrize("accel", ACCELS, ids=str)
@pytest.mark.parametrize(
    ("origin", "direction", "expected"),
    [
        ((1.5, 1.5, 3.0), (0, 0, -1), 3.0),  # straight down onto the ground
        ((0.5, 1.5, 1.0), (1, 0, 0), 3.5),  # horizontal into the wall face x = 4
        ((4.5, 1.5, 1.0), (1, 0, 0), 0.0),  # origin inside the wall column
        ((1.5, 1.5, 0.0), (1, 0, 0), 0.0),  # origin exactly on the ground (z = h is in S)
        ((-2.0, 1.5, 1.0), (1, 0, 0), 6.0),  # enters the tile from outside, then the wall
        ((-2.0, 1.5, -0.5), (1, 0, 0), 2.0),  # below the border column top: the border wall
        ((0.5, 1.5, 2.0), (1, 0, -1), 2.0 * S2),  # descends onto the ground top at x = 2.5
        ((2.5, 1.5, 4.0), (1, 0, -1), 2.0 * S2),  # clears the wall face, lands on its top
        ((0.5, 1.5, 3.0), (1, 0, 0), math.inf),  # passes over the wall and leaves the tile
        ((1.5, 1.5, 1.0), (0, 0, 1), math.inf),  # straight up
        ((0.5, 1.5, 1.0), (-1, 0, 0), math.inf),  # leaves the tile over low ground
    ],
)
def test_hand_computed_ranges(cast, origin, direction, expected, accel):
    """Ranges equal the hand-computed column-model hits, with and without every acceleration map."""
    t, hit = cast(WALL, origin, direction, accel=accel)
    assert not hit
    if math.isinf(expected):
        assert math.isinf(t)
    else:
        assert t == pytest.approx(expected, abs=1e-5)


def test_max_range_clips(cast):
    """A hit beyond max_range is +inf; a hit exactly at max_range counts."""
    assert math.isinf(cast(WALL, (0.5, 1.5, 1.0), (1, 0, 0), max_range=3.0)[0])
    assert cast(WALL, (0.5, 1.5, 1.0), (1, 0, 0), max_range=3.5)[0] == pytest.approx(3.5)


@pytest.mark.parametrize(
    ("goal", "max_range", "expected"),
    [
        ((2.5, 1.5, 1.0, 0.5), 10.0, True),  # sphere between origin and wall (entry t = 1.5 < 3.5)
        ((6.5, 1.5, 1.0, 0.5), 10.0, False),  # behind the wall: the terrain comes first
        ((2.5, 1.5, 1.0, 0.0), 10.0, False),  # radius 0: no sphere
        ((2.5, 1.5, 1.0, 0.5), 1.0, False),  # entry at 1.5 m beyond max_range 1 m
        ((0.5, 1.5, 1.2, 0.5), 10.0, True),  # origin inside the sphere: entry at t = 0
        ((2.5, 2.5, 1.0, 0.5), 10.0, False),  # 1 m to the side of the ray: missed
    ],
)
def test_goal_bit(cast, goal, max_range, expected):
    """The goal bit is set exactly when the sphere is entered before the terrain and within range."""
    assert cast(WALL, (0.5, 1.5, 1.0), (1, 0, 0), goal=goal, max_range=max_range)[1] is expected


def test_rotation_applies_to_camera_directions(tb):
    """World direction = rotations[n] @ directions[p]: a 90° yaw turns camera +x into world +y."""
    h = np.zeros((1, 6, 6), np.float32)
    h[0, 5, :] = 2.0  # wall along the far y edge, y ∈ [5, 6]
    scene = tb.scene(h, resolution=1.0)
    yaw90 = np.array([[[0, -1, 0], [1, 0, 0], [0, 0, 1]]], np.float32)
    ranges, _ = tb.raycast(
        scene,
        np.zeros(1, np.int64),
        np.array([[2.5, 1.5, 1.0]], np.float32),
        yaw90,
        np.array([[1, 0, 0]], np.float32),
        np.zeros((1, 4), np.float32),
    )
    assert ranges[0, 0] == pytest.approx(3.5)


def test_batched_tiles_match_reference(tb, nb, rng):
    """Many environments on several tiles, random rotations: equal to the NumPy reference (§7 tolerance)."""
    from scipy.spatial.transform import Rotation

    h = rng.uniform(0.0, 1.0, (3, 20, 30)).astype(np.float32)
    h[:, 8:12, 5:25] += 1.5
    n, p = 8, 200
    origins = np.stack([rng.uniform(-0.5, 3.5, n), rng.uniform(-0.5, 2.5, n), rng.uniform(0.5, 3.0, n)], 1)
    rotations = Rotation.random(n, random_state=1).as_matrix().astype(np.float32)
    d = rng.normal(size=(p, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    goals = np.concatenate([origins[:, :2] + 0.5, origins[:, 2:] - 0.2, np.full((n, 1), 0.3)], 1)
    args = (np.arange(n) % 3, origins.astype(np.float32), rotations, d, goals.astype(np.float32))
    want_t, want_g = nb.raycast(nb.scene(h, resolution=0.1), *args, max_range=4.0)
    got_t, got_g = tb.raycast(tb.scene(h, resolution=0.1), *args, max_range=4.0)
    assert np.array_equal(np.isinf(want_t), np.isinf(got_t))
    fin = np.isfinite(want_t)
    np.testing.assert_allclose(got_t[fin], want_t[fin], rtol=0, atol=1e-4 * (1 + want_t[fin].max()))
    assert np.array_equal(want_g, got_g)
    assert fin.mean() > 0.3 and want_g.any()  # the case is not vacuous


def test_acceleration_does_not_change_output(rng):
    """Every acceleration configuration returns the plain DDA's ranges (conservative maps, §7)."""
    h = rng.uniform(0.0, 0.3, (2, 24, 40)).astype(np.float32)
    h[:, 3:9, 10:14] = 2.0  # a tall block
    h[1, 15:20, 20:38] = -1.0  # a pit
    n, p = 4, 400
    origins = np.stack([rng.uniform(0, 4, n), rng.uniform(0, 2.4, n), rng.uniform(0.5, 2.5, n)], 1).astype(
        np.float32
    )
    rotations = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
    d = rng.normal(size=(p, 3))
    d[:, 2] = -np.abs(d[:, 2])
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    goals = np.zeros((n, 4), np.float32)
    outs = []
    for accel in ACCELS:
        b = TaichiBackend(accel=accel)
        outs.append(b.raycast(b.scene(h, resolution=0.1), np.arange(n) % 2, origins, rotations, d, goals)[0])
    for other in outs[1:]:
        assert np.array_equal(np.isinf(outs[0]), np.isinf(other))
        np.testing.assert_allclose(other, outs[0], rtol=1e-6, atol=1e-6)
    assert np.isfinite(outs[0]).mean() > 0.2  # enough hits for the comparison to mean something


def test_scene_holds_conservative_maps(tb):
    """The scene's maps bound the heights from above (max-pool) and record the tile maximum."""
    h = np.arange(24, dtype=np.float32).reshape(1, 4, 6)
    scene = TaichiBackend(accel=RaycastAccel(mip_blocks=(2,))).scene(h, resolution=1.0)
    assert scene.backend == "taichi" and scene.shape == (4, 6)
    assert scene.accel["hmax"][0] == 23.0
    # block (by, bx) = (1, 2) covers rows 2..3, columns 4..5: max h[3, 5] = 23
    assert scene.accel["mip"][0, 0, 1, 2] == 23.0
    assert scene.accel["mip"][0, 0, 0, 0] == 7.0  # rows 0..1, cols 0..1: h[1, 1] = 7
