"""The §6 physics on hand-made tiles: walls block, drops and the tile border are falls, the
footprint sets the attitude."""

from __future__ import annotations

import math

import pytest
import torch
from envtools import RES, flat_heights, paint, solved_tile

from leap import constants as C
from leap.learn.env import TilePool
from leap.learn.env.dynamics import block_radius, body_attitude, integrate_body, substeps


def _walk(pool, xy, yaw, v, steps, yaw_rate=0.0):
    """Integrate one body for ``steps`` control steps at constant (v, ψ̇); stops at a fall."""
    tile = torch.zeros(1, dtype=torch.int64)
    xy, yaw = torch.tensor([xy]), torch.tensor([yaw])
    path, falls, blocked = [xy], [], []
    for _ in range(steps):
        s = integrate_body(pool, tile, xy, yaw, torch.tensor([v]), torch.tensor([yaw_rate]))
        xy, yaw = s.xy, s.yaw
        path.append(xy)
        falls.append(bool(s.fall))
        blocked.append(bool(s.blocked))
        if s.fall:
            return path, falls, blocked, s
    return path, falls, blocked, s


def test_walking_into_a_pillar_is_blocked_forever_and_never_a_fall(pillar_tile):
    """Straight into a 1 m pillar at full speed: the body stops short of it and stays, no fall."""
    pool = TilePool.from_tiles([pillar_tile], backend="numpy")
    path, falls, blocked, _ = _walk(pool, (1.0, 1.5), 0.0, 1.5, 60)
    assert not any(falls)
    assert all(blocked[-40:])
    final = path[-1]
    assert torch.equal(path[-40], final)  # no motion for the last 40 steps
    # Stopped where the next sub-step would bring a pillar cell centre (x = 2.025) within the block
    # radius (0.15 m footprint + 2 cells = 0.25 m at 0.05 m cells).
    step = 1.5 * C.DT / substeps(RES)
    r = block_radius(RES)
    assert r == pytest.approx(0.25)
    assert 2.025 - r - step < float(final[0, 0]) <= 2.025 - r
    assert bool(pool.feasible_at(torch.zeros(1, dtype=torch.int64), final))


def test_block_radius_is_the_spec_value_at_native_resolution():
    """§6: 0.2 m at r = 0.025 m (footprint + two cells); footprint + two cells on coarser grids."""
    assert block_radius(0.025) == pytest.approx(C.BLOCK_RADIUS)
    assert block_radius(0.1) == pytest.approx(0.35)
    assert block_radius(0.01) == pytest.approx(C.BLOCK_RADIUS)


@pytest.mark.parametrize("resolution", [0.025, 0.05, 0.1])
def test_walking_into_a_wall_from_any_heading_never_falls(resolution):
    """At every grid resolution, a wall blocks from straight and oblique headings: never a fall."""
    h = flat_heights(resolution=resolution)
    paint(h, 2.0, 2.6, 0.9, 2.1, 1.0, resolution=resolution)
    tile = solved_tile(h, goal_xy=(3.5, 2.7), chain=[(0.5, 1.5), (3.5, 2.7)], resolution=resolution)
    pool = TilePool.from_tiles([tile], backend="numpy")
    for yaw in (-0.6, -0.3, 0.0, 0.2, 0.45):
        for y0 in (1.3, 1.5, 1.7):
            _, falls, blocked, _ = _walk(pool, (1.2, y0), yaw, 1.5, 12)
            assert not any(falls), (resolution, yaw, y0)
            if abs(yaw) < 0.35:  # these headings reach the wall's face within the 1.8 m walked
                assert blocked[-1], (resolution, yaw, y0)


def test_walking_off_a_platform_edge_falls_the_first_time_the_centre_enters_F(platform_tile):
    """Off a 0.5 m drop: every position before the fall is feasible, the fall point is the first in F."""
    pool = TilePool.from_tiles([platform_tile], backend="numpy")
    tile = torch.zeros(1, dtype=torch.int64)
    path, falls, blocked, last = _walk(pool, (2.0, 1.5), 0.0, 0.9, 30)
    assert falls[-1] and not any(falls[:-1]) and not any(blocked)
    assert not bool(last.out_of_tile)
    for p in path[:-1]:
        assert bool(pool.feasible_at(tile, p))
    fall_xy = path[-1]
    assert not bool(pool.feasible_at(tile, fall_xy))
    # The fall point is one sub-step past a feasible point: the first sub-step into F.
    sub = 0.9 * C.DT / substeps(RES)
    assert bool(pool.feasible_at(tile, fall_xy - torch.tensor([[sub, 0.0]])))
    # The 3×3 range sees the drop at the last platform cell (centre 2.475); dilated by 0.15 m, F
    # starts at the cell centred at 2.325, i.e. at x = 2.30: the fall point lies in [2.30, 2.30 + sub].
    assert 2.30 <= float(fall_xy[0, 0]) <= 2.30 + sub + 1e-6


def test_climbing_onto_a_high_platform_is_blocked(platform_tile):
    """From the low ground towards the 0.5 m platform: blocked, never a fall."""
    pool = TilePool.from_tiles([platform_tile], backend="numpy")
    path, falls, blocked, _ = _walk(pool, (3.3, 1.5), math.pi, 1.0, 40)
    assert not any(falls) and all(blocked[-20:])
    assert float(path[-1][0, 0]) > 2.475 + 0.2 - 1e-6


def test_a_low_step_is_climbed():
    """A 0.3 m step (≤ Δh_max) neither blocks nor makes a fall."""
    h = flat_heights()
    paint(h, 2.0, 4.0, 0.0, 3.0, 0.3)
    pool = TilePool.from_tiles(
        [solved_tile(h, goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])], backend="numpy"
    )
    path, falls, blocked, _ = _walk(pool, (1.0, 1.5), 0.0, 1.0, 20)
    assert not any(falls) and not any(blocked) and float(path[-1][0, 0]) == pytest.approx(3.0, abs=1e-4)


def test_leaving_the_tile_is_a_fall(flat_tile):
    """Walking towards the tile border falls on entering F's border band, flagged out_of_tile."""
    pool = TilePool.from_tiles([flat_tile], backend="numpy")
    path, falls, _, last = _walk(pool, (0.6, 1.5), math.pi, 1.0, 20)
    assert falls[-1] and bool(last.out_of_tile)
    # Border band: cells with (ix + 1)·r ≤ 0.15 m, i.e. ix ≤ 2 → x < 0.15.
    assert 0.15 - 1.0 * C.DT / substeps(RES) <= float(path[-1][0, 0]) < 0.15


def test_yaw_turns_while_blocked(pillar_tile):
    """A blocked body still turns: yaw integrates ψ̇·dt every step."""
    pool = TilePool.from_tiles([pillar_tile], backend="numpy")
    s = integrate_body(
        pool,
        torch.zeros(1, dtype=torch.int64),
        torch.tensor([[1.82, 1.5]]),
        torch.tensor([0.0]),
        torch.tensor([1.0]),
        torch.tensor([0.5]),
    )
    assert bool(s.blocked) and float(s.yaw) == pytest.approx(0.05)


def test_attitude_follows_the_footprint_normal():
    """On a plane h = 0.2·x the body pitches nose-up by atan(0.2); on flat ground R = Rz(ψ)."""
    r = RES
    w, hh = 80, 60
    xs = (torch.arange(w) + 0.5) * r
    heights = (0.2 * xs)[None, :].repeat(hh, 1).numpy()
    pool = TilePool.from_tiles(
        [solved_tile(heights, goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])], backend="numpy"
    )
    rot = body_attitude(
        pool,
        torch.zeros(2, dtype=torch.int64),
        torch.tensor([[2.0, 1.5], [2.0, 1.5]]),
        torch.tensor([0.0, math.pi / 2]),
    )
    a = math.atan(0.2)
    torch.testing.assert_close(rot[0, :, 0], torch.tensor([math.cos(a), 0.0, math.sin(a)]), atol=1e-5, rtol=0)
    torch.testing.assert_close(
        rot[0, :, 2], torch.tensor([-math.sin(a), 0.0, math.cos(a)]), atol=1e-5, rtol=0
    )
    # Heading +y across the slope: no pitch, rolled so that body z is the normal.
    torch.testing.assert_close(rot[1, :, 0], torch.tensor([0.0, 1.0, 0.0]), atol=1e-5, rtol=0)
