"""Host-side construction of conservative raycast acceleration maps (§7), shared by backends.

Everything here is NumPy/SciPy on the host and is built once per scene. Each map is
*conservative* for the column solid S of §1: it only ever says "no terrain above z here" where
that is true, so a raycaster that uses it to leap returns exactly what it returns without it.

* :func:`max_mipmap` — max-pooled height grids at one or several block sizes (a single block
  size is the classic coarse broad-phase grid; several form a hierarchical max-mipmap).
* :func:`occupancy_levels` / :func:`occupancy_distance` — for a few height levels z_k per tile,
  the 2D Chebyshev distance transform of the occupancy {h > z_k}: a ray above z_k at cell c is
  free of terrain while it stays inside the square of cells within distance D_k(c) − 1 of c.

Heights are indexed ``h[t, iy, ix]`` (§1); distances are in cells.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

__all__ = ["max_mipmap", "max_pool", "occupancy_distance", "occupancy_levels"]


def _check_heights(heights: np.ndarray) -> np.ndarray:
    heights = np.asarray(heights)
    if heights.ndim != 3 or min(heights.shape) < 1:
        raise ValueError(f"heights must have shape (T, H, W) with T, H, W ≥ 1, got {heights.shape}")
    if heights.dtype != np.float32:
        raise TypeError(f"heights must have dtype float32, got {heights.dtype}")
    return heights


def max_pool(heights: np.ndarray, block: int) -> np.ndarray:
    """Max of ``heights`` over ``block × block`` cell blocks.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        block: Block side B ≥ 1 [cells].

    Returns:
        Block maxima [m], shape (T, ceil(H/B), ceil(W/B)), float32; block (by, bx) covers cells
        iy ∈ [by·B, (by+1)·B) ∩ [0, H), ix likewise (partial blocks at the far edges).
    """
    heights = _check_heights(heights)
    block = int(block)
    if block < 1:
        raise ValueError(f"block must be ≥ 1 cell, got {block}")
    t, h, w = heights.shape
    hb, wb = -(-h // block), -(-w // block)
    padded = np.full((t, hb * block, wb * block), -np.inf, np.float32)
    padded[:, :h, :w] = heights
    return padded.reshape(t, hb, block, wb, block).max(axis=(2, 4))


def max_mipmap(heights: np.ndarray, blocks: Sequence[int]) -> np.ndarray:
    """Max-pooled grids at several block sizes, packed into one array.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        blocks: Block sides [cells], each ≥ 1 (e.g. ``(4, 16, 64)``; one entry = a plain coarse
            grid).

    Returns:
        Shape (T, len(blocks), ceil(H/b0), ceil(W/b0)), float32, b0 = min(blocks); level l holds
        :func:`max_pool` (heights, blocks[l]) in its top-left corner and -inf elsewhere.
    """
    heights = _check_heights(heights)
    blocks = [int(b) for b in blocks]
    if not blocks or min(blocks) < 1:
        raise ValueError(f"blocks must be a non-empty sequence of sizes ≥ 1, got {blocks}")
    t, h, w = heights.shape
    b0 = min(blocks)
    out = np.full((t, len(blocks), -(-h // b0), -(-w // b0)), -np.inf, np.float32)
    for lvl, b in enumerate(blocks):
        pooled = max_pool(heights, b)
        out[:, lvl, : pooled.shape[1], : pooled.shape[2]] = pooled
    return out


def occupancy_levels(heights: np.ndarray, num_levels: int) -> np.ndarray:
    """Height levels z_k per tile for :func:`occupancy_distance`: quantiles of its heights.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        num_levels: K ≥ 1.

    Returns:
        Levels [m], shape (T, K), float32, ascending per tile: the distinct quantiles
        q = 0, 1/K, …, (K−1)/K of the tile's heights, padded with +inf (a level no ray is above).
    """
    heights = _check_heights(heights)
    k = int(num_levels)
    if k < 1:
        raise ValueError(f"num_levels must be ≥ 1, got {num_levels}")
    out = np.full((heights.shape[0], k), np.inf, np.float32)
    for t in range(heights.shape[0]):
        q = np.unique(np.quantile(heights[t], np.arange(k) / k, method="lower").astype(np.float32))
        out[t, : q.size] = q
    return out


def occupancy_distance(heights: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Chebyshev distance [cells] from each cell to the nearest cell higher than each level.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        levels: Levels z_k [m], shape (T, K), float32 (from :func:`occupancy_levels`).

    Returns:
        D, shape (T, K, H, W), int16: D[t, k, iy, ix] = min over cells c' with h[c'] > z_k of
        max(|ix − ix'|, |iy − iy'|) (0 on such cells; max(H, W) when there is none). Every cell
        within Chebyshev distance D − 1 of (ix, iy) has h ≤ z_k; outside the tile there is no
        terrain (§1), so the square may be clipped by the tile boundary only in the ray's favour.
    """
    heights = _check_heights(heights)
    levels = np.asarray(levels, np.float32)
    t, h, w = heights.shape
    if levels.ndim != 2 or levels.shape[0] != t:
        raise ValueError(f"levels must have shape ({t}, K), got {levels.shape}")
    far = max(h, w)
    if far > np.iinfo(np.int16).max:
        raise ValueError(f"tiles larger than {np.iinfo(np.int16).max} cells are not supported, got {h} × {w}")
    out = np.empty((t, levels.shape[1], h, w), np.int16)
    for ti in range(t):
        for k, z in enumerate(levels[ti]):
            occupied = heights[ti] > z
            if not occupied.any():
                out[ti, k] = far
                continue
            d = ndimage.distance_transform_cdt(~occupied, metric="chessboard")
            out[ti, k] = np.minimum(d, far)
    return out
