"""Host-side acceleration maps (``leap.backends.accel``, §7): hand-computed pools and distances."""

from __future__ import annotations

import numpy as np
import pytest

from leap.backends import accel


def test_max_pool_partial_blocks():
    """2 × 2 maxima of a 3 × 5 grid, with partial blocks at the far edges."""
    h = np.arange(15, dtype=np.float32).reshape(1, 3, 5)
    # rows: [0..4], [5..9], [10..14]
    np.testing.assert_array_equal(accel.max_pool(h, 2)[0], [[6, 8, 9], [11, 13, 14]])


def test_max_mipmap_packs_levels():
    """Levels sit in the top-left of a grid sized for the finest block; the rest is −inf."""
    h = np.arange(16, dtype=np.float32).reshape(1, 4, 4)
    mip = accel.max_mipmap(h, (4, 2))
    assert mip.shape == (1, 2, 2, 2)
    np.testing.assert_array_equal(mip[0, 1], [[5, 7], [13, 15]])
    assert mip[0, 0, 0, 0] == 15 and np.isneginf(mip[0, 0]).sum() == 3


def test_occupancy_distance_chessboard():
    """Chebyshev distance to the nearest cell above each level; no such cell → max(H, W)."""
    h = np.zeros((1, 5, 6), np.float32)
    h[0, 1, 1] = 1.0
    d = accel.occupancy_distance(h, np.array([[0.5, 2.0]], np.float32))
    assert d.dtype == np.int16 and d.shape == (1, 2, 5, 6)
    iy, ix = np.mgrid[0:5, 0:6]
    np.testing.assert_array_equal(d[0, 0], np.maximum(np.abs(iy - 1), np.abs(ix - 1)))
    assert (d[0, 1] == 6).all()


def test_occupancy_levels_are_ascending_quantiles():
    """Levels are the distinct lower quantiles k/K of the heights, padded with +inf."""
    h = np.array([[[0, 0, 0, 1], [1, 2, 3, 3]]], np.float32)  # sorted: 0 0 0 1 1 2 3 3
    # q = 0, 1/4, 1/2, 3/4 → sorted index floor(q·7) = 0, 1, 3, 5 → 0, 0, 1, 2 → distinct 0, 1, 2
    np.testing.assert_array_equal(accel.occupancy_levels(h, 4)[0], [0, 1, 2, np.inf])


@pytest.mark.parametrize("bad", [np.zeros((2, 2), np.float32), np.zeros((1, 2, 2), np.float64)])
def test_bad_heights_are_refused(bad):
    """Heights must be (T, H, W) float32."""
    with pytest.raises((ValueError, TypeError), match="heights"):
        accel.max_pool(bad, 2)
