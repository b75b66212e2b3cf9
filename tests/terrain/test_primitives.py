"""Rasterisation primitives: hand-computed goldens on tiny grids, mirroring, resolution independence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from leap.terrain import primitives as P


def test_box_covers_cells_whose_centre_is_inside():
    """A box sets exactly the cells whose centres (ix + ½)·r lie inside it (§1)."""
    # r = 1 m on a 4 × 3 m extent: centres x ∈ {0.5, 1.5, 2.5, 3.5}, y ∈ {0.5, 1.5, 2.5}.
    # Box x ∈ [0.9, 2.6], y ∈ [1.0, 2.2] contains the centres x = 1.5, 2.5 and y = 1.5.
    h = P.rasterise([P.box(1.75, 1.6, 1.7, 1.2, 2.0)], (4.0, 3.0), 1.0)
    want = np.zeros((3, 4))
    want[1, 1:3] = 2.0
    np.testing.assert_array_equal(h, want)


def test_ramp_is_linear_in_u_golden():
    """A ramp from z0 = 0 to z1 = 1 over x ∈ [0, 4] reads u = x/4 at the cell centres."""
    h = P.rasterise([P.ramp(2.0, 0.5, 4.0, 1.0, 0.0, 1.0)], (4.0, 1.0), 1.0)
    np.testing.assert_allclose(h, [[0.125, 0.375, 0.625, 0.875]], atol=1e-12)


def test_ramp_rotated_by_pi_runs_the_other_way():
    """The u axis follows the angle: at angle π the ramp rises towards −x."""
    h = P.rasterise([P.ramp(2.0, 0.5, 4.0, 1.0, 0.0, 1.0, angle=math.pi)], (4.0, 1.0), 1.0)
    np.testing.assert_allclose(h, [[0.875, 0.625, 0.375, 0.125]], atol=1e-12)


def test_profiles_golden():
    """Arch and stairs at hand-picked u: arch z_end + rise·(1 − (2u − 1)²); stairs in equal treads."""
    arch = P.Arch(z_end=0.2, rise=1.0)
    np.testing.assert_allclose(arch(np.array([0.0, 0.25, 0.5, 1.0])), [0.2, 0.95, 1.2, 0.2])
    stairs = P.Stairs(z0=0.0, z1=1.0, n=3)
    np.testing.assert_allclose(stairs(np.array([0.0, 0.3, 0.34, 0.7, 1.0])), [0.0, 0.0, 0.5, 1.0, 1.0])


def test_steps_op_golden():
    """A 3-tread flight over x ∈ [0, 3] at r = 1: one tread per cell, 0, 0.15, 0.3."""
    h = P.rasterise([P.steps(1.5, 0.5, 3.0, 1.0, 0.0, 0.3, 3)], (3.0, 1.0), 1.0)
    np.testing.assert_allclose(h, [[0.0, 0.15, 0.3]], atol=1e-12)


def test_annulus_and_moat_membership():
    """A moat ring (inner 1, width 1) around (2.5, 2.5) sets centres with 1 ≤ ρ ≤ 2 only."""
    h = P.rasterise([P.moat(2.5, 2.5, 1.0, 1.0, -1.0)], (5.0, 5.0), 1.0)
    xs = np.arange(5) + 0.5
    rho = np.hypot(xs[None, :] - 2.5, xs[:, None] - 2.5)
    np.testing.assert_array_equal(h, np.where((rho >= 1.0) & (rho <= 2.0), -1.0, 0.0))
    assert h[2, 2] == 0.0 and h[2, 0] == -1.0 and h[0, 0] == 0.0  # centre, ρ = 2, ρ = 2√2


def test_modes_max_min_add():
    """'max' raises, 'min' lowers, 'add' adds; later ops act on earlier results."""
    ops = [
        P.box(1.0, 0.5, 2.0, 1.0, 1.0),
        P.box(0.5, 0.5, 1.0, 1.0, 0.5, mode="max"),  # cell 0: max(1, 0.5) = 1
        P.box(1.5, 0.5, 1.0, 1.0, 0.25, mode="min"),  # cell 1: min(1, 0.25) = 0.25
        P.box(1.0, 0.5, 2.0, 1.0, 0.5, mode="add"),
    ]  # both + 0.5
    np.testing.assert_allclose(P.rasterise(ops, (2.0, 1.0), 1.0), [[1.5, 0.75]])


def test_pillar_is_a_max_op():
    """A pillar never lowers the ground it stands on."""
    h = P.rasterise([P.box(1.0, 1.0, 2.0, 2.0, 3.0), P.pillar(1.0, 1.0, 2.0, 1.0)], (2.0, 2.0), 1.0)
    np.testing.assert_array_equal(h, np.full((2, 2), 3.0))


def _random_layout(rng: np.random.Generator) -> list[P.Op]:
    ops = []
    for _ in range(12):
        cx, cy = rng.uniform(0, 16), rng.uniform(0, 10)
        kind = rng.integers(4)
        if kind == 0:
            ops.append(
                P.ramp(cx, cy, rng.uniform(0.5, 4), rng.uniform(0.5, 3), 0.0, 1.0, angle=rng.uniform(-3, 3))
            )
        elif kind == 1:
            ops.append(P.plank(cx, cy, cx + rng.uniform(-3, 3), cy + rng.uniform(-3, 3), 0.6, 0.2, rise=0.4))
        elif kind == 2:
            ops.append(P.moat(cx, cy, rng.uniform(0.5, 1.5), 0.8, -1.0))
        else:
            ops.append(P.pillar(cx, cy, 0.5, rng.uniform(0.5, 2), angle=rng.uniform(0, 1)))
    return ops


@pytest.mark.parametrize(("flip_x", "flip_y"), [(True, False), (False, True), (True, True)])
def test_flipped_layout_is_the_mirrored_raster(rng, flip_x, flip_y):
    """Mirroring the ops (Op.flipped) equals mirroring the rasterised heights."""
    ops = _random_layout(rng)
    extent = (16.0, 10.0)
    h = P.rasterise(ops, extent, 0.1)
    hf = P.rasterise([op.flipped(extent, flip_x, flip_y) for op in ops], extent, 0.1)
    want = h[:, ::-1] if flip_x else h
    want = want[::-1] if flip_y else want
    np.testing.assert_allclose(hf, want, atol=1e-9)


def test_rasterisation_is_resolution_independent(rng):
    """Grids at r and r/3 sample one layout: the coarse centres are every third fine centre."""
    ops = _random_layout(rng)
    coarse = P.rasterise(ops, (16.0, 10.0), 0.2)
    fine = P.rasterise(ops, (16.0, 10.0), 0.2 / 3)
    np.testing.assert_allclose(coarse, fine[1::3, 1::3], atol=1e-9)


def test_grid_shape_and_bad_resolution():
    """16 × 10 m at 0.025 m is (400, 640); a resolution that does not divide the extent is refused."""
    assert P.grid_shape((16.0, 10.0), 0.025) == (400, 640)
    assert P.grid_shape((16.0, 10.0), 0.1) == (100, 160)
    with pytest.raises(ValueError, match="whole number of cells"):
        P.grid_shape((16.0, 10.0), 0.03)
    with pytest.raises(ValueError, match="resolution"):
        P.grid_shape((16.0, 10.0), -0.1)


def test_bad_shapes_and_modes_are_refused():
    """Degenerate shapes, an annulus with inner ≥ radius, and unknown modes raise naming the problem."""
    with pytest.raises(ValueError, match="length and width"):
        P.Rect(cx=0, cy=0, length=0, width=1)
    with pytest.raises(ValueError, match="inner < radius"):
        P.Disk(cx=0, cy=0, radius=1, inner=1)
    with pytest.raises(ValueError, match="mode"):
        P.box(0, 0, 1, 1, 0, mode="paint")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown shape"):
        P.shape_from_json({"shape": "hexagon"})


def test_shape_json_round_trip():
    """to_json/shape_from_json reproduce rectangles and annuli exactly."""
    for s in (
        P.Rect(cx=1.5, cy=2.0, length=3.0, width=0.6, angle=0.3),
        P.Disk(cx=1.0, cy=2.0, radius=2.0, inner=1.0),
    ):
        assert P.shape_from_json(s.to_json()) == s


def test_value_noise_interpolates_its_lattice(rng):
    """The jitter equals its lattice values at lattice points and stays within ±amplitude between."""
    noise = P.value_noise(rng, (4.0, 2.0), amplitude=0.03, cell=0.5)
    lat = np.arange(0, 4.01, 0.5), np.arange(0, 2.01, 0.5)
    np.testing.assert_allclose(noise(lat[0][:-1], lat[1][:-1]), noise.values[:-1, :-1], atol=1e-12)
    xs, ys = np.linspace(0, 3.99, 97), np.linspace(0, 1.99, 43)
    v = noise(xs, ys)
    assert np.abs(v).max() <= 0.03 + 1e-12
    # C¹ smoothstep: neighbouring samples 4 cm apart differ by ≤ 1.5 · (2 · 0.03 / 0.5) · 0.04 m.
    assert np.abs(np.diff(v, axis=1)).max() <= 1.5 * 0.12 * (xs[1] - xs[0]) + 1e-12


def test_inject_pits_keep_their_margin(rng):
    """Injected pits keep ≥ margin of free ground to obstacles, keep-outs, the border and each other."""
    r = 0.1
    ops = [P.box(8.0, 5.0, 2.0, 2.0, 1.0)]
    plan = P.rasterise(ops, (16.0, 10.0), r)
    blocked = np.zeros(plan.shape, bool)
    blocked[40:60, 70:90] = True  # the box's cells
    keep = [P.Disk(cx=3.0, cy=5.0, radius=1.0)]
    cfg = P.PitConfig(count=(8, 8), margin=1.0)
    pits = P.inject_pits(rng, plan, blocked, r, cfg, keep_out=keep)
    assert len(pits) >= 3
    fine = 0.025
    obstacle = P.shapes_mask([P.Rect(cx=8.0, cy=5.0, length=2.0, width=2.0), *keep], (16.0, 10.0), fine)
    for i, op in enumerate(pits):
        assert op.profile.z < -0.4  # fatal: deeper than Δh_max below the ground (0 here)
        mine = P.shapes_mask([op.shape], (16.0, 10.0), fine)
        others = obstacle | P.shapes_mask([p.shape for j, p in enumerate(pits) if j != i], (16.0, 10.0), fine)
        dist = ndimage.distance_transform_edt(~others) * fine
        assert dist[mine].min() >= cfg.margin - 2 * r
        ys, xs = np.nonzero(mine)
        border = np.minimum.reduce([xs, ys, 639 - xs, 399 - ys]) * fine
        assert border.min() >= cfg.margin - 2 * r
