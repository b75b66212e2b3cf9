"""Triangle meshes of heightmaps for the mesh-BVH baseline ray-casters (SPEC §1).

Two meshings of the same heightmap:

* :func:`column_mesh` — the *exact* column geometry of §1: a flat top per cell and a vertical wall
  quad wherever neighbouring columns differ (and around the tile border, down to a floor below the
  lowest column). Runs of equal-height cells along x are merged into one top quad, and runs of
  identical wall quads along the wall are merged, which shrinks the mesh (and helps the baseline)
  without changing the surface. A BVH ray query on this mesh sees exactly the surface our DDA sees.
* :func:`heightfield_mesh` — IsaacLab's piecewise-linear triangulation
  (``isaaclab/terrains/height_field/utils.py: convert_height_field_to_mesh`` without the slope
  threshold): one vertex per sample (here: per cell centre) and two triangles per quad between four
  neighbouring samples. It is a *different* surface (slopes instead of steps), reported separately.

Both return float32 vertices (V, 3) and int32 triangle indices (F, 3), with an xy offset so several
tiles can be laid out side by side in one mesh, as IsaacLab's terrain importer does.
"""

from __future__ import annotations

import numpy as np


def _runs(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of equal consecutive rows of ``keys`` (M, k) -> (row of run, start, stop)."""
    change = np.ones(len(keys), dtype=bool)
    change[1:] = np.any(keys[1:] != keys[:-1], axis=1)
    starts = np.flatnonzero(change)
    stops = np.append(starts[1:], len(keys))
    return starts, stops, keys[starts]


def _quads_to_mesh(quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q, 4, 3) quad corners in order around the quad -> vertices (4Q, 3), triangles (2Q, 3)."""
    q = len(quads)
    verts = quads.reshape(-1, 3).astype(np.float32)
    base = (np.arange(q, dtype=np.int64) * 4)[:, None]
    tris = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])], axis=0)
    return verts, tris.astype(np.int32)


def _top_quads(h: np.ndarray, r: float) -> np.ndarray:
    """Top quads of every cell, runs of equal height along x merged."""
    H = h.shape[0]
    quads = []
    for iy in range(H):
        row = h[iy]
        starts, stops, vals = _runs(row[:, None])
        x0, x1 = starts * r, stops * r
        y0, y1 = iy * r, (iy + 1) * r
        z = vals[:, 0]
        n = len(starts)
        quad = np.empty((n, 4, 3))
        quad[:, 0] = np.stack([x0, np.full(n, y0), z], -1)
        quad[:, 1] = np.stack([x1, np.full(n, y0), z], -1)
        quad[:, 2] = np.stack([x1, np.full(n, y1), z], -1)
        quad[:, 3] = np.stack([x0, np.full(n, y1), z], -1)
        quads.append(quad)
    return np.concatenate(quads, axis=0)


def _wall_quads(hp: np.ndarray, r: float, axis: int) -> np.ndarray:
    """Wall quads between neighbouring cells of the floor-padded heightmap ``hp`` (H+2, W+2).

    ``axis = 1``: walls at x = const between cells (ix, ix+1); ``axis = 0``: walls at y = const.
    Runs of identical (low, high) walls along the wall direction are merged.
    """
    if axis == 0:
        hp = hp.T  # walls at y = const become walls at "x" = const of the transposed map
    a, b = hp[:, :-1], hp[:, 1:]  # (rows, boundaries): cells left/right of each boundary
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    quads = []
    for k in range(lo.shape[1]):
        keys = np.stack([lo[:, k], hi[:, k]], -1)
        starts, stops, vals = _runs(keys)
        keep = vals[:, 1] > vals[:, 0]
        if not keep.any():
            continue
        s0 = (starts[keep] - 1) * r  # padded row j covers [(j-1)·r, j·r)
        s1 = (stops[keep] - 1) * r
        zl, zh = vals[keep, 0], vals[keep, 1]
        # boundary k lies between padded cells k and k+1, i.e. at world coordinate k·r
        c = np.full(len(s0), k * r)
        n = len(s0)
        quad = np.empty((n, 4, 3))
        # corners (c, s, z) in the wall's plane; mapped to (x, y) or (y, x) below
        quad[:, 0] = np.stack([c, s0, zl], -1)
        quad[:, 1] = np.stack([c, s1, zl], -1)
        quad[:, 2] = np.stack([c, s1, zh], -1)
        quad[:, 3] = np.stack([c, s0, zh], -1)
        quads.append(quad)
    if not quads:
        return np.zeros((0, 4, 3))
    out = np.concatenate(quads, axis=0)
    if axis == 1:
        # rows were y (padded), boundaries x: (c, s) = (x, y)
        return out
    return out[:, :, [1, 0, 2]]


def column_mesh(
    heights: np.ndarray,
    resolution: float,
    *,
    offset: tuple[float, float] = (0.0, 0.0),
    floor_margin: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The exact column solid's surface (§1) as a triangle mesh.

    Args:
        heights: Heights [m], shape (H, W), float32, ``h[iy, ix]``.
        resolution: Cell size r [m].
        offset: World xy of the tile corner [m].
        floor_margin: The border walls go down to ``min(h) − floor_margin`` [m].

    Returns:
        vertices (V, 3) float32 [m] and triangles (F, 3) int32.
    """
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"heights must have shape (H, W), got {h.shape}")
    floor = float(h.min()) - floor_margin
    hp = np.pad(h, 1, constant_values=floor)
    quads = np.concatenate(
        [_top_quads(h, resolution), _wall_quads(hp, resolution, 1), _wall_quads(hp, resolution, 0)], axis=0
    )
    quads[..., 0] += offset[0]
    quads[..., 1] += offset[1]
    return _quads_to_mesh(quads)


def heightfield_mesh(
    heights: np.ndarray, resolution: float, *, offset: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """IsaacLab-style piecewise-linear triangulation: a vertex per cell centre, 2 triangles per quad.

    Args:
        heights: Heights [m], shape (H, W), ``h[iy, ix]``.
        resolution: Cell size r [m].
        offset: World xy of the tile corner [m].

    Returns:
        vertices (H·W, 3) float32 [m] and triangles (2·(H−1)·(W−1), 3) int32.
    """
    h = np.asarray(heights, dtype=np.float64)
    H, W = h.shape
    iy, ix = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    verts = np.stack([(ix + 0.5) * resolution + offset[0], (iy + 0.5) * resolution + offset[1], h], -1)
    idx = np.arange(H * W).reshape(H, W)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=0)
    return verts.reshape(-1, 3).astype(np.float32), tris.astype(np.int32)


def concat_meshes(meshes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate (vertices, triangles) pairs into one mesh."""
    verts, tris, base = [], [], 0
    for v, t in meshes:
        verts.append(v)
        tris.append(t + base)
        base += len(v)
    return np.concatenate(verts, 0), np.concatenate(tris, 0)
