"""The mesh-BVH baselines see the same surface as the column model (§1)."""

from __future__ import annotations

import numpy as np
import pytest

from leap.bench.meshes import column_mesh, heightfield_mesh

pytest.importorskip("warp")


def _bvh(heights, r, origins, dirs, kind="column"):
    from leap.bench.baseline import build_mesh_scene, bvh_raycast

    scene = build_mesh_scene(heights[None], r, kind=kind)
    n = len(origins)
    rot = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
    return bvh_raycast(
        scene, np.zeros(n, np.int64), origins.astype(np.float32), rot, dirs.astype(np.float32), max_range=50.0
    )


def test_column_mesh_vertical_rays_hit_every_top(rng):
    """A vertical ray over each cell centre hits that cell's top exactly."""
    h = (rng.integers(0, 4, (7, 9)) * 0.3).astype(np.float32)
    iy, ix = np.unravel_index(np.arange(h.size), h.shape)
    origins = np.stack([(ix + 0.5) * 0.5, (iy + 0.5) * 0.5, np.full(h.size, 5.0)], -1)
    t = _bvh(h, 0.5, origins, np.array([[0.0, 0.0, -1.0]]))[:, 0]
    np.testing.assert_allclose(t, 5.0 - h.ravel(), atol=1e-5)


def test_column_mesh_horizontal_rays_hit_walls(rng):
    """A horizontal ray along +x stops at the first column at least as high as the ray (a wall)."""
    h = (rng.integers(0, 4, (7, 9)) * 0.3).astype(np.float32)
    z = 0.45
    origins = np.stack([np.full(7, -1.0), (np.arange(7) + 0.5) * 0.5, np.full(7, z)], -1)
    t = _bvh(h, 0.5, origins, np.array([[1.0, 0.0, 0.0]]))[:, 0]
    expected = []
    for row in h:
        cols = np.flatnonzero(row >= z)
        expected.append(1.0 + cols[0] * 0.5 if len(cols) else np.inf)
    np.testing.assert_allclose(t, expected, atol=1e-5)


def test_column_mesh_merges_flat_runs():
    """A flat tile needs one top quad per row plus the four border walls' runs."""
    v, t = column_mesh(np.zeros((4, 6), np.float32), 0.5)
    # 4 rows × 1 merged top quad + 4 border walls (each one merged run) = 8 quads = 16 triangles
    assert t.shape == (16, 3)
    assert v.shape == (32, 3)


def test_heightfield_mesh_shape():
    """IsaacLab's triangulation: one vertex per sample, two triangles per quad of samples."""
    v, t = heightfield_mesh(np.zeros((4, 6), np.float32), 0.5)
    assert v.shape == (24, 3) and t.shape == (2 * 3 * 5, 3)
    assert t.max() == 23 and t.min() == 0
