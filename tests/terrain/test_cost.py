"""Tests of feasibility and the cost fields (SPEC §3, §4): hand-made tiles with goldens."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap import constants as C
from leap.terrain import cost as K


# ------------------------------------------------------------------------------------------------
# §3 feasibility
# ------------------------------------------------------------------------------------------------
def test_step_marks_both_adjacent_cells_untraversable():
    """A 0.5 m step between ix = 9 and 10 marks exactly those two columns; a 0.4 m step marks none."""
    h = np.zeros((6, 20), np.float32)
    h[:, 10:] = 0.5
    expected = np.zeros((6, 20), bool)
    expected[:, 9:11] = True
    np.testing.assert_array_equal(K.untraversable(h), expected)
    h[:, 10:] = 0.4  # range 0.4 is not > Δh_max
    assert not K.untraversable(h).any()


def test_untraversable_clips_neighbourhood_at_the_border():
    """At the tile edge only in-tile neighbours count: a high first column marks columns 0 and 1."""
    h = np.zeros((4, 6), np.float32)
    h[:, 0] = 1.0
    expected = np.zeros((4, 6), bool)
    expected[:, :2] = True
    np.testing.assert_array_equal(K.untraversable(h), expected)


@pytest.mark.parametrize(("resolution", "count"), [(0.1, 9), (0.05, 29), (0.025, 113)])
def test_disk_footprint_counts(resolution, count):
    """The 0.15 m disk holds the Gauss-circle count of cells (centres within the radius, inclusive).

    r = 0.1: i² + j² ≤ 2.25 → the 3 × 3 block (9); r = 0.05: ≤ 9 → 29; r = 0.025: ≤ 36 → 113
    (the 4 cells at distance exactly 6 included although 0.15/0.025 = 5.999999999999999).
    """
    disk = K.disk_offsets(C.FOOTPRINT_RADIUS, resolution)
    assert disk.sum() == count
    np.testing.assert_array_equal(disk, disk.T)
    np.testing.assert_array_equal(disk, disk[::-1])


@pytest.mark.parametrize(("resolution", "band"), [(0.025, 6), (0.1, 1), (0.05, 3)])
def test_border_band_is_infeasible(resolution, band):
    """Flat tile: exactly the cells within 0.15 m of an outside cell centre are infeasible."""
    h = np.zeros((20, 24), np.float32)
    feasible = K.feasible_mask(h, resolution=resolution)
    expected = np.zeros((20, 24), bool)
    expected[band:-band, band:-band] = True
    np.testing.assert_array_equal(feasible, expected)


def gap_tile(gap_cells: int) -> np.ndarray:
    """r = 0.025 m: a 1 m high wall across rows 28..31 with an opening of ``gap_cells`` columns."""
    h = np.zeros((60, 80), np.float32)
    h[28:32, :] = 1.0
    h[28:32, 20 : 20 + gap_cells] = 0.0
    return h


@pytest.mark.parametrize(
    ("gap_m", "open_columns"),
    [(0.25, 0), (0.275, 0), (0.35, 0), (0.375, 1), (0.45, 4)],
)
def test_dilation_seals_gaps_narrower_than_the_body(gap_m, open_columns):
    """Openings < 0.3 m are sealed; the first passable one has 2·6 + 3 = 15 cells (0.375 m).

    The two opening cells next to the wall are untraversable themselves (3×3 range), and a cell
    needs > 6 cells (0.15 m) to each of them, so g cells leave g − 14 feasible columns.
    """
    g = round(gap_m / 0.025)
    feasible = K.feasible_mask(gap_tile(g), resolution=0.025)
    through = feasible[28:32].all(axis=0)  # columns feasible across the whole wall thickness
    assert through.sum() == open_columns
    assert feasible[28:32].any(axis=0).sum() == open_columns  # and no partly open column


# ------------------------------------------------------------------------------------------------
# §4 clearance and cost fields
# ------------------------------------------------------------------------------------------------
def test_clearance_is_exact_euclidean():
    """One infeasible cell: a (3, 4) cell offset is 0.5 m away (exact EDT, not a chamfer)."""
    feasible = np.ones((20, 30), bool)
    feasible[5, 10] = False
    d = K.clearance(feasible, resolution=0.1)
    assert d.dtype == np.float32
    assert d[5, 10] == 0.0
    assert d[9, 13] == pytest.approx(0.5)  # (Δx, Δy) = (3, 4) cells
    assert d[5, 11] == pytest.approx(0.1) and d[6, 11] == pytest.approx(0.1 * math.sqrt(2))


def test_clearance_counts_the_outside_as_infeasible():
    """All-feasible 5 × 5 at r = 1 m: the centre is 3 m from the nearest outside cell centre."""
    d = K.clearance(np.ones((5, 5), bool), resolution=1.0)
    assert d[2, 2] == 3.0 and d[0, 0] == 1.0 and d[0, 2] == 1.0


def test_cost_clearance_term_golden():
    """a = 1 + w_c·max(0, δ − d_c)² at 0.1/0.2/0.5/0.6 m from an infeasible column; +inf on it."""
    h = np.zeros((30, 40), np.float32)
    feasible = np.ones((30, 40), bool)
    feasible[:, 20] = False
    cost, slope = K.cost_fields(h, feasible, resolution=0.1)
    row = cost[15]
    # δ − d: 0.475 → 1 + 10·0.225625 = 3.25625; 0.375 → 2.40625; 0.075 → 1.05625; < 0 → 1.
    assert row[19] == pytest.approx(3.25625, rel=1e-6)
    assert row[18] == pytest.approx(2.40625, rel=1e-6)
    assert row[15] == pytest.approx(1.05625, rel=1e-6)
    assert row[14] == 1.0
    assert np.isinf(cost[:, 20]).all() and np.isfinite(cost[feasible]).all()
    assert cost.dtype == np.float32 and slope.dtype == np.float32 and slope.shape == (30, 40, 2)
    assert not slope.any()


def test_slope_on_a_plane_is_sqrt_wh_times_k():
    """h = k·x: s = (sqrt(w_h)·k, 0) on every feasible cell (one-sided at the edges, still exact)."""
    r, k = 0.05, 0.3
    ix = np.arange(40)
    h = np.tile((k * (ix + 0.5) * r).astype(np.float32), (30, 1))
    feasible = K.feasible_mask(h, resolution=r)
    _, slope = K.cost_fields(h, feasible, resolution=r)
    np.testing.assert_allclose(slope[feasible][:, 0], math.sqrt(C.W_H) * k, rtol=1e-5)
    np.testing.assert_allclose(slope[feasible][:, 1], 0.0, atol=1e-6)
    assert not slope[~feasible].any()


def test_slope_is_one_sided_next_to_infeasible_cells():
    """h[ix] = (ix·0.1)² with ix = 5 infeasible: backward at 4, forward at 6, central at 3, 0 between two."""
    r = 0.1
    ix = np.arange(12)
    h = np.tile(((ix * r) ** 2).astype(np.float32), (3, 1))
    feasible = np.ones((3, 12), bool)
    feasible[:, 5] = False
    feasible[:, 8] = feasible[:, 10] = False  # ix = 9 is feasible between two infeasible cells
    _, slope = K.cost_fields(h, feasible, resolution=r, w_h=0.5)
    sx = slope[1, :, 0] / math.sqrt(0.5)
    assert sx[3] == pytest.approx((0.16 - 0.04) / 0.2, rel=1e-5)  # central: 0.6
    assert sx[4] == pytest.approx((0.16 - 0.09) / 0.1, rel=1e-5)  # backward: 0.7
    assert sx[6] == pytest.approx((0.49 - 0.36) / 0.1, rel=1e-5)  # forward: 1.3
    assert sx[9] == 0.0 and sx[5] == 0.0
    assert sx[0] == pytest.approx((0.01 - 0.0) / 0.1, rel=1e-5)  # left neighbour outside: forward
    assert not slope[..., 1].any()  # rows are identical, and rows 0/2 are one-sided in y: still 0


def test_goal_mask_for_marks_the_containing_cell():
    """goal (0.25, 0.14) m at r = 0.1 is cell (ix, iy) = (2, 1); an exact boundary point floors up."""
    mask = K.goal_mask_for((4, 5), (0.25, 0.14), resolution=0.1)
    assert mask.sum() == 1 and mask[1, 2]
    assert K.goal_mask_for((4, 5), (0.2, 0.35), resolution=0.1)[3, 2]  # 0.2/0.1 == 2.0 exactly
    with pytest.raises(ValueError, match="goal_xy"):
        K.goal_mask_for((4, 5), (0.5, 0.1), resolution=0.1)


def test_bad_inputs_name_the_argument():
    """Wrong shapes, dtypes and scalars raise errors naming the argument."""
    h = np.zeros((4, 5), np.float32)
    with pytest.raises(ValueError, match="heights"):
        K.untraversable(np.zeros((2, 4, 5), np.float32))
    with pytest.raises(TypeError, match="heights"):
        K.untraversable(np.zeros((4, 5), np.int32))
    with pytest.raises(ValueError, match="heights must be finite"):
        K.feasible_mask(np.full((4, 5), np.nan, np.float32), resolution=0.1)
    with pytest.raises(ValueError, match="resolution"):
        K.feasible_mask(h, resolution=0.0)
    with pytest.raises(TypeError, match="feasible"):
        K.clearance(np.ones((4, 5)), resolution=0.1)
    with pytest.raises(ValueError, match="feasible must have shape"):
        K.cost_fields(h, np.ones((4, 6), bool), resolution=0.1)
    with pytest.raises(ValueError, match="w_c"):
        K.cost_fields(h, np.ones((4, 5), bool), resolution=0.1, w_c=-1.0)


# ------------------------------------------------------------------------------------------------
# Brute-force oracle of the whole §3/§4 field pipeline
# ------------------------------------------------------------------------------------------------
def _brute_force_fields(h: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """§3/§4 written out cell by cell: (feasible, d_c, a, s) with the outside infeasible."""
    H, W = h.shape
    hd = h.astype(np.float64)
    blocked = np.zeros((H, W), bool)
    for iy in range(H):
        for ix in range(W):
            blk = h[max(0, iy - 1) : iy + 2, max(0, ix - 1) : ix + 2]
            blocked[iy, ix] = blk.max() - blk.min() > np.float32(C.DH_MAX)
    n = int(C.FOOTPRINT_RADIUS / r) + 2
    feasible = np.ones((H, W), bool)
    for iy in range(H):
        for ix in range(W):
            for jy in range(iy - n, iy + n + 1):
                for jx in range(ix - n, ix + n + 1):
                    near = math.hypot((jx - ix) * r, (jy - iy) * r) <= C.FOOTPRINT_RADIUS + 1e-12
                    outside = not (0 <= jx < W and 0 <= jy < H)
                    if near and (outside or blocked[jy, jx]):
                        feasible[iy, ix] = False
    bad = np.array(
        [
            (jx, jy)
            for jy in range(-1, H + 1)
            for jx in range(-1, W + 1)
            if not (0 <= jx < W and 0 <= jy < H) or not feasible[jy, jx]
        ]
    )
    d_c = np.zeros((H, W))
    a = np.full((H, W), np.inf)
    s = np.zeros((H, W, 2))
    for iy in range(H):
        for ix in range(W):
            d_c[iy, ix] = np.hypot(bad[:, 0] - ix, bad[:, 1] - iy).min() * r
            if not feasible[iy, ix]:
                continue
            a[iy, ix] = 1 + C.W_C * max(0.0, C.CLEARANCE_CUTOFF - d_c[iy, ix]) ** 2
            for c, (dx, dy) in enumerate([(1, 0), (0, 1)]):
                ok_p = 0 <= ix + dx < W and 0 <= iy + dy < H and feasible[iy + dy, ix + dx]
                ok_m = 0 <= ix - dx < W and 0 <= iy - dy < H and feasible[iy - dy, ix - dx]
                if ok_p and ok_m:
                    g = (hd[iy + dy, ix + dx] - hd[iy - dy, ix - dx]) / (2 * r)
                elif ok_p:
                    g = (hd[iy + dy, ix + dx] - hd[iy, ix]) / r
                elif ok_m:
                    g = (hd[iy, ix] - hd[iy - dy, ix - dx]) / r
                else:
                    g = 0.0
                s[iy, ix, c] = math.sqrt(C.W_H) * g
    return feasible, d_c, a, s


@pytest.mark.parametrize("resolution", [0.05, 0.1, 0.2])
def test_fields_match_a_cell_by_cell_oracle(resolution):
    """feasible_mask, clearance and cost_fields equal §3/§4 evaluated cell by cell on random tiles."""
    rng = np.random.default_rng(7)
    for _ in range(4):
        H, W = rng.integers(14, 22, 2)
        h = rng.uniform(0, 0.05, (H, W)) + rng.uniform(0.3, 1.0, (H, W)) * (rng.uniform(size=(H, W)) < 0.01)
        h = h.astype(np.float32)
        feasible, d_c, a, s = _brute_force_fields(h, resolution)
        assert feasible.any() and not feasible.all()  # both kinds of cell are exercised
        got_feasible = K.feasible_mask(h, resolution=resolution)
        np.testing.assert_array_equal(got_feasible, feasible)
        np.testing.assert_allclose(K.clearance(got_feasible, resolution=resolution), d_c, atol=1e-6)
        cost, slope = K.cost_fields(h, got_feasible, resolution=resolution)
        np.testing.assert_allclose(cost, a, rtol=1e-6)
        np.testing.assert_allclose(slope, s, atol=1e-5)
