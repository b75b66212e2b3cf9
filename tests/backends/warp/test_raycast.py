"""The Warp raycaster (§7): hand-computed goldens, conservative acceleration maps, the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

import leap
from leap.backends.warp import raycast as wr

R = 0.5
"""Golden tile resolution [m]: 8 × 4 cells = 4 m × 2 m."""


@pytest.fixture(scope="module")
def scene(backend):
    """Tile 0: ground at 0 with a column ix = 5 (x ∈ [2.5, 3]) of height 1 across all rows; tile 1 at −5."""
    h = np.zeros((2, 4, 8), np.float32)
    h[0, :, 5] = 1.0
    h[1] = -5.0
    return backend.scene(h, resolution=R)


def _cast(backend, scene, origin, direction, *, goal=(0, 0, 0, 0), max_range=10.0, tile=0):
    d = np.asarray(direction, np.float64)
    ranges, hit = backend.raycast(
        scene,
        np.array([tile], np.int64),
        np.array([origin], np.float32),
        np.eye(3, dtype=np.float32)[None],
        (d / np.linalg.norm(d))[None].astype(np.float32),
        np.array([goal], np.float32),
        max_range=max_range,
    )
    return float(ranges[0, 0]), bool(hit[0, 0])


@pytest.mark.parametrize(
    ("origin", "direction", "expected"),
    [
        ((0.25, 1.0, 0.5), (1, 0, 0), 2.25),  # wall face x = 2.5
        ((2.0, 1.0, 2.0), (0.6, 0, -0.8), 1.25),  # over the wall edge, onto the top z = 1 at x = 2.75
        ((1.0, 1.0, 1.0), (0, 0, -1), 1.0),  # straight down onto the ground
        ((0.25, 0.25, 1.0), (1, 0, -1), math.sqrt(2)),  # 45° down: ground at x = 1.25
        ((2.75, 1.0, 0.5), (1, 0, 0), 0.0),  # origin inside the column: 0
        ((-1.0, 1.0, -0.5), (1, 0, 0), 1.0),  # from outside the tile: the border wall x = 0
        ((3.5, 1.0, 0.5), (-1, 0, 0), 0.5),  # −x into the column's far face x = 3
        ((1.0, 1.0, 0.5), (0, 0, 1), math.inf),  # straight up
        ((1.0, 1.0, 0.5), (0, 1, 0), math.inf),  # level, along the ground, leaves the tile
        ((5.0, 1.0, 1.0), (1, 0, -0.1), math.inf),  # away from the tile
    ],
)
def test_golden_ranges(backend, scene, origin, direction, expected):
    """Ranges on the column solid, computed by hand on the golden tile."""
    t, hit = _cast(backend, scene, origin, direction)
    assert not hit
    if math.isinf(expected):
        assert math.isinf(t)
    else:
        assert t == pytest.approx(expected, abs=1e-6)


def test_tile_selection_and_range_clip(backend, scene):
    """Tile 1 (pit at −5) is selected per env; a hit beyond max_range reads +inf."""
    assert _cast(backend, scene, (1.0, 1.0, 1.0), (0, 0, -1), tile=1)[0] == pytest.approx(6.0)
    assert math.isinf(_cast(backend, scene, (1.0, 1.0, 1.0), (0, 0, -1), tile=1, max_range=5.9)[0])


def test_goal_bit(backend, scene):
    """The goal bit: sphere before the terrain → set; behind the wall, out of range, or radius 0 → unset."""
    ray = ((0.25, 1.0, 0.5), (1, 0, 0))  # wall at t = 2.25
    assert _cast(backend, scene, *ray, goal=(1.25, 1.0, 0.5, 0.25)) == (pytest.approx(2.25), True)
    assert not _cast(backend, scene, *ray, goal=(3.5, 1.0, 0.5, 0.25))[1]  # behind the wall
    assert not _cast(backend, scene, *ray, goal=(1.25, 1.0, 0.5, 0.0))[1]  # no sphere
    assert not _cast(backend, scene, *ray, goal=(1.25, 1.0, 0.5, 0.25), max_range=0.5)[1]  # entry at t = 0.75
    assert _cast(backend, scene, *ray, goal=(0.25, 1.0, 0.5, 0.1))[1]  # origin inside the sphere


def test_accel_rejects_non_power_of_two():
    """Mipmap sides must be powers of two (the walk shifts by their log2); 3 is refused by name."""
    with pytest.raises(ValueError, match="powers of two"):
        wr.build_accel(np.zeros((1, 4, 4), np.float32), block=3)


def test_accel_maps_are_block_maxima(rng):
    """coarse is the max over (partial) B × B blocks, coarse2 over R × R blocks of it, tile_max over the tile."""
    h = rng.normal(size=(2, 11, 13)).astype(np.float32)
    acc = wr.build_accel(h, block=4, ratio=2)
    coarse, coarse2 = acc["coarse"].numpy(), acc["coarse2"].numpy()
    assert coarse.shape == (2, 3, 4) and coarse2.shape == (2, 2, 2)
    assert coarse[1, 2, 3] == h[1, 8:, 12:].max() and coarse[0, 1, 2] == h[0, 4:8, 8:12].max()
    assert coarse2[0, 1, 1] == h[0, 8:, 8:].max() and coarse2[1, 0, 0] == h[1, :8, :8].max()
    np.testing.assert_array_equal(acc["tile_max"].numpy(), h.max(axis=(1, 2)))


def _random_rays(rng, h, r, n=6, p=400):
    t, rows, cols = h.shape
    ext = np.array([cols * r, rows * r])
    origins = np.concatenate([rng.uniform(-0.3, 1.3, (n, 2)) * ext, rng.uniform(-0.5, 2.5, (n, 1))], 1)
    rotations = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    d = rng.normal(size=(p, 3))
    d[:3] = [[0, 0, -1], [1, 0, 0], [0, 1, 0]]  # vertical and axis-parallel rays
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    goals = np.concatenate([origins + rng.normal(0, 1.0, (n, 3)), rng.uniform(0.2, 0.8, (n, 1))], 1)
    goals[0, 3] = 0.0  # an env without a sphere
    f = np.float32
    return (rng.integers(0, t, n), origins.astype(f), rotations.astype(f), d.astype(f), goals.astype(f))


@pytest.mark.parametrize("quantised", [False, True])
def test_mipmap_shape_does_not_change_output(rng, quantised):
    """The acceleration is conservative: every (B, R), incl. B = 1 (every cell walked), gives identical output."""
    h = rng.random((2, 23, 37)).astype(np.float32) * 1.5
    if quantised:
        h = np.round(h * 4) / 4  # plateaus: many exact ties with the block maxima
    rays = _random_rays(rng, h, 0.1)
    ref = wr.raycast(wr.build_accel(h, block=1, ratio=1), 0.1, *rays, 4.0)
    for b, r in ((4, 1), (8, 1), (16, 1), (4, 4), (2, 8), (16, 2)):
        got = wr.raycast(wr.build_accel(h, block=b, ratio=r), 0.1, *rays, 4.0)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


def test_matches_numpy_reference(backend, rng):
    """Random rays (from inside, above, below and outside the tile) agree with the NumPy reference."""
    h = (rng.random((3, 30, 50)) * 2.0).astype(np.float32)
    rays = _random_rays(rng, h, 0.1)
    ref_backend = leap.get_backend("numpy")
    want_t, want_hit = ref_backend.raycast(ref_backend.scene(h, resolution=0.1), *rays, max_range=6.0)
    got_t, got_hit = backend.raycast(backend.scene(h, resolution=0.1), *rays, max_range=6.0)
    np.testing.assert_array_equal(np.isfinite(got_t), np.isfinite(want_t))
    fin = np.isfinite(want_t)
    np.testing.assert_array_less(np.abs(got_t[fin] - want_t[fin]), 1e-4 * (1 + want_t[fin]))
    np.testing.assert_array_equal(got_hit, want_hit)
    assert 0.1 < fin.mean() < 0.9 and 0 < want_hit.sum()  # the case exercises hits, misses and goal bits


def test_levels_layout(rng):
    """`levels` holds, per tile, the heights, coarse and coarse2 row-major: the block the walk indexes."""
    h = rng.normal(size=(3, 9, 14)).astype(np.float32)
    acc = wr.build_accel(h, block=2, ratio=4)
    coarse, coarse2 = acc["coarse"].numpy(), acc["coarse2"].numpy()
    assert coarse.shape == (3, 5, 7) and coarse2.shape == (3, 2, 2)
    per_tile = acc["levels"].numpy().reshape(3, 9 * 14 + 5 * 7 + 2 * 2)
    for t in range(3):
        want = np.concatenate([h[t].ravel(), coarse[t].ravel(), coarse2[t].ravel()])
        np.testing.assert_array_equal(per_tile[t], want)


def test_accel_rejects_int32_overflow():
    """Scenes beyond the walk's int32 index or exact float32 grid lines are refused by name, before any copy."""
    huge = np.broadcast_to(np.zeros((1, 1, 1), np.float32), (8192, 512, 512))  # 2^31 cells, no memory
    with pytest.raises(ValueError, match="int32"):
        wr.build_accel(huge)
    wide = np.broadcast_to(np.zeros((1, 1, 1), np.float32), (1, 1, 2**24))  # 16 M cells in one row
    with pytest.raises(ValueError, match="2\\^24"):
        wr.build_accel(wide)


def _corridor(with_post: bool):
    """16 × 48 cells of 1 m: ground 0, a 1 m wall across all rows at ix = 40 — or, with_post, only
    a 1 m post at (ix, iy) = (41, 9), beside the ray of _count_iterations."""
    h = np.zeros((1, 16, 48), np.float32)
    if with_post:
        h[0, 9, 41] = 1.0
    else:
        h[0, :, 40] = 1.0
    return h


def _count_iterations(h, block, ratio):
    """Range and walk iterations of the ray from (0.5, 8.5, 0.5) m along +x, r = 1 m."""
    its = wp.zeros((1, 1), dtype=wp.int32, device="cpu")
    ranges, _ = wr.raycast(
        wr.build_accel(h, block=block, ratio=ratio),
        1.0,
        np.zeros(1, np.int32),
        np.array([[0.5, 8.5, 0.5]], np.float32),
        np.eye(3, dtype=np.float32)[None],
        np.array([[1.0, 0.0, 0.0]], np.float32),
        np.zeros((1, 4), np.float32),
        100.0,
        iterations=its,
    )
    return float(ranges[0, 0]), int(its.numpy()[0, 0])


@pytest.mark.parametrize(
    ("block", "ratio", "expected"),
    [
        (1, 1, 41),  # every cell 0..40
        (4, 1, 12),  # blocks 0..9 skipped, block 10 descended, cell 40 hit
        (4, 4, 7),  # groups 0, 1 skipped, group 2 descended, blocks 8, 9 skipped, block 10, cell 40
    ],
)
def test_iterations_skip_then_descend_golden(block, ratio, expected):
    """Hand-counted walk iterations to the wall at x = 40 m: each level skips, then descends to the hit."""
    assert _count_iterations(_corridor(False), block, ratio) == (39.5, expected)


def test_iterations_descend_then_climb_golden():
    """Hand-counted at B = R = 4: a post beside the ray makes block 10 descend; the walk crosses cells
    40..43 without a hit, climbs back to block 11 at line 44, skips it and leaves the tile (11 iterations)."""
    t, n = _count_iterations(_corridor(True), 4, 4)
    assert math.isinf(t) and n == 11
    assert _count_iterations(_corridor(True), 1, 1)[1] == 48  # the plain walk: all 48 cells


def test_tile_edges_and_partial_nodes(rng):
    """Rays along and across the tile edges of a tile that is no multiple of B·R give the plain walk's bits."""
    h = (rng.random((1, 19, 21)) * 0.5).astype(np.float32)
    r = 0.1
    n = 8
    origins = np.zeros((n, 3), np.float32)
    origins[:, 0] = [0.0, 2.1, 1.0, -0.5, 2.6, 1.05, 0.0, 2.1]  # on the edges x = 0, W; outside
    origins[:, 1] = [0.5, 1.0, 0.0, 0.95, 1.9, 1.9, 0.0, 1.9]  # on the edges y = 0, H; corners
    origins[:, 2] = 0.6
    d = rng.normal(size=(64, 3))
    d[:8] = [
        [1, 0, 0],
        [-1, 0, 0],
        [0, 1, 0],
        [0, -1, 0],
        [1, 1, -0.2],
        [-1, -1, -0.2],
        [1, -1, -0.1],
        [0, 0, -1],
    ]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = (
        np.zeros(n, np.int32),
        origins,
        np.broadcast_to(np.eye(3, dtype=np.float32), (n, 3, 3)).copy(),
        d.astype(np.float32),
        np.zeros((n, 4), np.float32),
    )
    ref = wr.raycast(wr.build_accel(h, block=1, ratio=1), r, *rays, 5.0)
    assert 0 < np.isfinite(ref[0]).mean() < 1
    for b, q in ((4, 4), (8, 2), (2, 2)):
        got = wr.raycast(wr.build_accel(h, block=b, ratio=q), r, *rays, 5.0)
        np.testing.assert_array_equal(got[0], ref[0])


def _cuda_available() -> bool:
    import torch

    from leap.backends.warp import runtime as rt

    if not torch.cuda.is_available():
        return False
    rt.ensure_init()
    return wp.is_cuda_available()


@pytest.mark.cuda
def test_cuda_bit_identical_to_cpu(rng):
    """Without FMA contraction the CUDA kernel returns the CPU device's ranges and goal bits bit for bit."""
    torch = pytest.importorskip("torch")
    if not _cuda_available():
        pytest.skip("needs CUDA in torch and Warp")
    h = (rng.random((3, 30, 50)) * 2.0).astype(np.float32)
    rays = _random_rays(rng, h, 0.1, n=8, p=2000)
    want = wr.raycast(wr.build_accel(h), 0.1, *rays, 6.0)
    got = wr.raycast(
        wr.build_accel(torch.from_numpy(h).cuda()),
        0.1,
        *(torch.from_numpy(np.asarray(x)).cuda() for x in rays),
        6.0,
    )
    np.testing.assert_array_equal(got[0].cpu().numpy(), want[0])
    np.testing.assert_array_equal(got[1].cpu().numpy(), want[1])
