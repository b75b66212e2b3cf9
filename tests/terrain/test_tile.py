"""The Tile container: validation, the column-model lookups, feature masks."""

from __future__ import annotations

import numpy as np
import pytest

from leap.terrain.primitives import Rect
from leap.terrain.tile import Tile


def _tile(heights: np.ndarray, r: float = 0.5) -> Tile:
    return Tile(
        family="islands",
        seed=0,
        resolution=r,
        heights=heights,
        spawn_xy=(0.25, 0.25),
        spawn_yaw=0.0,
        goal_xy=(1.75, 0.75),
        goal_z=1.2,
        features={"plank": Rect(cx=1.0, cy=0.5, length=1.0, width=0.4).to_json(), "notes": {"k": 1}},
    )


def test_height_at_reads_the_column_containing_the_point():
    """height_at returns h[floor(y/r), floor(x/r)] (§1: cell (ix, iy) covers [ix·r, (ix+1)·r))."""
    h = np.arange(8, dtype=np.float32).reshape(2, 4)  # r = 0.5: a 2 × 1 m tile
    t = _tile(h)
    assert t.shape == (2, 4) and t.extent == (2.0, 1.0)
    np.testing.assert_array_equal(
        t.height_at([[0.0, 0.0], [0.49, 0.49], [0.5, 0.0], [1.99, 0.99]]), np.float32([0, 0, 1, 7])
    )
    assert float(t.height_at((1.2, 0.7))) == 6.0
    assert t.goal_xyz == (1.75, 0.75, 1.2)


def test_points_outside_the_tile_are_refused():
    """There is no terrain outside the tile (§1): cell_of/height_at raise, naming the extent."""
    t = _tile(np.zeros((2, 4), np.float32))
    for p in ((2.0, 0.5), (-0.01, 0.5), (0.5, 1.0)):
        with pytest.raises(ValueError, match="inside the tile"):
            t.height_at(p)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        t.cell_of([1.0, 2.0, 3.0])


def test_heights_are_validated_and_read_only():
    """Heights must be a finite float32 (H, W) array and are frozen with the tile."""
    with pytest.raises(TypeError, match="float32"):
        _tile(np.zeros((2, 4)))
    with pytest.raises(TypeError, match="float32"):
        _tile(np.zeros(4, np.float32))
    bad = np.zeros((2, 4), np.float32)
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        _tile(bad)
    t = _tile(np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="read-only"):
        t.heights[0, 0] = 1.0


def test_feature_mask_and_unknown_feature():
    """feature_mask rasterises the named shape at the tile's resolution; an unknown name lists the known ones."""
    t = _tile(np.zeros((2, 4), np.float32))
    # Plank x ∈ [0.5, 1.5], y ∈ [0.3, 0.7]. At r = 0.5 no centre row (y = 0.25, 0.75) is inside;
    # at r = 0.25 the rows y = 0.375, 0.625 and columns x = 0.625 … 1.375 (ix = 2..5) are.
    assert not t.feature_mask("plank").any()
    fine = Tile(**{**t.__dict__, "resolution": 0.25, "heights": np.zeros((4, 8), np.float32)})
    want = np.zeros((4, 8), bool)
    want[1:3, 2:6] = True
    np.testing.assert_array_equal(fine.feature_mask("plank"), want)
    with pytest.raises(KeyError, match="plank"):
        t.feature_mask("bridge")
    with pytest.raises(KeyError):
        t.feature_mask("notes")
