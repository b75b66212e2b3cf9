"""Unit tests of the environment's parts: tile pool, curriculum, squash, EMA, gimbal, camera,
gaze, observation terms and reward — each alone, with hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch
from envtools import RES

from leap import constants as C
from leap.learn.env import TilePool, cpu_test_config
from leap.learn.env.camera import camera_pose, gimbal_rotation, integrate_gimbal, sphere_entry
from leap.learn.env.curriculum import Curriculum, struggling, time_budget, time_budget_steps
from leap.learn.env.dynamics import Actuation, squash_actions, substeps
from leap.learn.env.gaze import SweepGaze
from leap.learn.env.observations import gt_maps, privileged_vector, view_points
from leap.learn.env.reward import progress, reward


@pytest.fixture(scope="module")
def pool(pillar_tile, flat_tile) -> TilePool:
    return TilePool.from_tiles([pillar_tile, flat_tile], backend="numpy")


# -- tile pool -----------------------------------------------------------------------------------
def test_pool_lookup_reads_containing_cell_and_outside_is_infeasible(pool):
    """Lookups read the cell containing the point; off the tile φ = inf, infeasible, no height."""
    tile = torch.tensor([0, 0, 0, 0])
    xy = torch.tensor(
        [[2.0, 1.2], [1.999, 1.2], [-0.01, 1.0], [1.0, 3.0]]
    )  # pillar corner, left of it, outside ×2
    h = pool.height_at(tile, xy)
    assert h[0] == 1.0 and h[1] == 0.0 and torch.isnan(h[2:]).all()
    assert torch.isinf(pool.phi_at(tile, xy)[2:]).all()
    assert not pool.feasible_at(tile, xy)[[0, 2, 3]].any()
    assert pool.heights.shape == (2, 60, 80) and pool.chain_points.shape == (2, 3, 2)
    assert pool.family.tolist() == [C.FAMILIES.index("pillars")] * 2 and pool.instance.tolist() == [3, 0]


def test_chain_point_measures_difficulty_from_the_goal(pool):
    """d = 1 is the chain start, d = 0 the goal end; d = 0.5 lies at half the arc length."""
    # Tile 0 chain: (0.5,1.5) → (1.5,2.6) → (3.5,2.7); segment lengths √2.21 and √4.01.
    l1, l2 = math.sqrt(1.0 + 1.21), math.sqrt(4.0 + 0.01)
    tile = torch.zeros(3, dtype=torch.int64)
    p = pool.chain_point(tile, torch.tensor([1.0, 0.0, 0.5]))
    half = (l1 + l2) / 2 - l1  # distance into segment 2
    want = torch.tensor([[0.5, 1.5], [3.5, 2.7], [1.5 + 2.0 * half / l2, 2.6 + 0.1 * half / l2]])
    torch.testing.assert_close(p, want, atol=1e-5, rtol=0)
    # Tile 1 (two points, padded to three): d = 0.25 → 3/4 of the way along.
    torch.testing.assert_close(
        pool.chain_point(torch.tensor([1]), torch.tensor([0.25])), torch.tensor([[2.75, 1.5]])
    )


def test_pool_rejects_mismatched_tiles(flat_tile):
    """Tiles of different shapes cannot be stacked; the message names the tile."""
    import dataclasses

    small = dataclasses.replace(
        flat_tile, tile=dataclasses.replace(flat_tile.tile, heights=flat_tile.tile.heights[:10])
    )
    with pytest.raises(ValueError, match=r"tiles\[1\]"):
        TilePool.from_tiles([flat_tile, small], backend="numpy")


# -- curriculum ----------------------------------------------------------------------------------
def test_curriculum_update_by_hand():
    """+0.05 on success, −0.05 on fall / struggling timeout, 0 on a progressing timeout, clip [0, 1]."""
    cur = Curriculum(6, initial=0.5)
    cur.difficulty = torch.tensor([0.5, 0.5, 0.5, 0.5, 1.0, 0.02])
    done = torch.tensor([True, True, True, True, True, False])
    success = torch.tensor([True, False, False, False, True, False])
    fall = torch.tensor([False, True, False, False, False, False])
    timeout = torch.tensor([False, False, True, True, False, False])
    phi_end = torch.tensor([0.1, math.inf, 6.0, 4.0, 0.2, 1.0])
    phi0 = torch.full((6,), 10.0)
    st = struggling(fall=fall, timeout=timeout, phi_end=phi_end, phi0=phi0)
    assert st.tolist() == [False, True, True, False, False, False]
    cur.update(done, success=success, struggle=st)
    torch.testing.assert_close(cur.difficulty, torch.tensor([0.55, 0.45, 0.45, 0.5, 1.0, 0.02]))
    cur.difficulty = torch.tensor([0.03] * 6)
    cur.update(
        torch.ones(6, dtype=torch.bool),
        success=torch.zeros(6, dtype=torch.bool),
        struggle=torch.ones(6, dtype=torch.bool),
    )
    assert cur.difficulty.tolist() == [0.0] * 6


def test_time_budget_formula():
    """T = 40 s + 110 s·φ(x0)/φ(x0*): 40 s, 95 s and 150 s; 950 steps at dt = 0.1 s."""
    phi_star = torch.tensor([8.0, 8.0, 8.0])
    phi0 = torch.tensor([0.0, 4.0, 8.0])
    torch.testing.assert_close(time_budget(phi0, phi_star), torch.tensor([40.0, 95.0, 150.0]))
    assert time_budget_steps(phi0, phi_star, 0.1).tolist() == [400, 950, 1500]


# -- actuation -----------------------------------------------------------------------------------
def test_squash_maps_to_ranges():
    """Affine tanh: 0 → range centre, ±large → the range ends, atanh(0.5) → 3/4 of the range."""
    raw = torch.tensor(
        [[0.0, 0.0, 0.0, 0.0], [20.0, 20.0, 20.0, 20.0], [-20.0, -20.0, -20.0, -20.0], [math.atanh(0.5)] * 4]
    )
    out = squash_actions(raw)
    torch.testing.assert_close(out[0], torch.tensor([0.6, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(out[1], torch.tensor([1.5, 1.5, 0.9, 0.9]))
    torch.testing.assert_close(out[2], torch.tensor([-0.3, -1.5, -0.9, -0.9]))
    torch.testing.assert_close(out[3], torch.tensor([1.05, 0.75, 0.45, 0.45]))


def test_actuation_ema_and_scales():
    """u_t = α·(scale·a_t) + (1 − α)·u_{t−1} on (v, ψ̇); resample draws within the ranges."""
    act = Actuation.zeros(2)
    act.speed_scale = torch.tensor([0.5, 1.0])
    act.yaw_scale = torch.tensor([1.0, 0.8])
    act.alpha = torch.tensor([0.2, 0.4])
    cmd = torch.tensor([[1.0, 1.0], [1.0, -1.0]])
    torch.testing.assert_close(act.smooth(cmd), torch.tensor([[0.1, 0.2], [0.4, -0.32]]))
    torch.testing.assert_close(act.smooth(cmd), torch.tensor([[0.18, 0.36], [0.64, -0.512]]))
    g = torch.Generator().manual_seed(0)
    big = Actuation.zeros(1000)
    big.resample(torch.ones(1000, dtype=torch.bool), g)
    assert 0.5 <= big.speed_scale.min() and big.speed_scale.max() <= 1.0
    assert 0.15 <= big.alpha.min() and big.alpha.max() <= 0.45 and big.u.abs().max() == 0


def test_substeps_never_exceed_one_cell():
    """At 1.5 m/s and dt 0.1 s: 6 sub-steps at 0.025 m, 3 at 0.05 m, 2 at 0.1 m."""
    assert [substeps(r) for r in (0.025, 0.05, 0.1)] == [6, 3, 2]


# -- gimbal and camera ---------------------------------------------------------------------------
def test_gimbal_integrates_and_clips():
    """Angles integrate the rates and clip at ±85° / ±60°; the produced rate drops at a limit."""
    pan = torch.tensor([0.0, C.PAN_LIMIT - 0.01])
    tilt = torch.tensor([0.0, -C.TILT_LIMIT + 0.05])
    p, t, rates = integrate_gimbal(pan, tilt, torch.tensor([0.9, 0.9]), torch.tensor([-0.9, -0.9]), 0.1)
    torch.testing.assert_close(p, torch.tensor([0.09, C.PAN_LIMIT]))
    torch.testing.assert_close(t, torch.tensor([-0.09, -C.TILT_LIMIT]))
    torch.testing.assert_close(rates, torch.tensor([[0.9, -0.9], [0.1, -0.5]]), atol=1e-5, rtol=0)


def test_camera_pose_pan_left_tilt_down():
    """Pan +90° looks along body +y; tilt −90° looks down; origin 0.3 m ahead, 0.4 m up."""
    axis = gimbal_rotation(torch.tensor([math.pi / 2, 0.0]), torch.tensor([0.0, -math.pi / 2]))[:, :, 0]
    torch.testing.assert_close(axis, torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]), atol=1e-6, rtol=0)
    yaw = math.pi / 2  # body heading +y
    rot = torch.tensor(
        [[[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]]
    )
    origin, cam = camera_pose(torch.tensor([[1.0, 2.0, 0.5]]), rot, torch.tensor([0.0]), torch.tensor([-0.3]))
    torch.testing.assert_close(origin, torch.tensor([[1.0, 2.3, 0.9]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(
        cam[0, :, 0], torch.tensor([0.0, math.cos(0.3), -math.sin(0.3)]), atol=1e-6, rtol=0
    )
    torch.testing.assert_close(cam[0].T @ cam[0], torch.eye(3), atol=1e-6, rtol=0)


def test_sphere_entry_by_hand():
    """A ray from 3 m away hits a 0.5 m sphere at t = 2.5; from inside at the exit; a miss is inf."""
    o = torch.tensor([[0.0, 0.0, 0.0], [3.0, 0.1, 0.0]])
    d = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])
    c = torch.tensor([[3.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    t = sphere_entry(o, d, c, torch.tensor([0.5, 0.5]))
    exit_t = math.sqrt(0.25 - 0.01)
    torch.testing.assert_close(t, torch.tensor([[2.5, math.inf], [exit_t, exit_t]]))


# -- gaze ----------------------------------------------------------------------------------------
def test_sweep_target_formula():
    """pan = 85°·sin(2πt/12 + φ1), tilt = −30° + 30°·sin(2πt/7.4 + φ2)."""
    sw = SweepGaze(cpu_test_config(), 2)
    sw.phase = torch.tensor([[0.0, 0.0], [math.pi / 2, -math.pi / 2]])
    pan, tilt = sw.target(torch.tensor([3.0, 0.0]))
    torch.testing.assert_close(pan, torch.tensor([C.PAN_LIMIT, C.PAN_LIMIT]))
    torch.testing.assert_close(
        tilt,
        torch.tensor(
            [math.radians(-30) + math.radians(30) * math.sin(2 * math.pi * 3 / 7.4), math.radians(-60)]
        ),
    )


def test_sweep_rates_are_limited():
    """A far target is approached at 0.9 rad/s, never faster."""
    sw = SweepGaze(cpu_test_config(), 1)
    rates = sw.rates(torch.tensor([-1.0]), torch.tensor([0.5]), torch.tensor([3.0]))
    torch.testing.assert_close(rates, torch.tensor([[0.9, -0.9]]))


# -- observation terms ---------------------------------------------------------------------------
def test_privileged_vector_layout_by_hand():
    """[family one-hot 5 | instance one-hot 100 | d | clip(φ/φ*) | goal (3)]; inf φ and held-out seeds."""
    v = privileged_vector(
        family=torch.tensor([2, 4]),
        instance=torch.tensor([7, -1]),
        difficulty=torch.tensor([0.3, 1.0]),
        phi=torch.tensor([5.0, math.inf]),
        phi_star=torch.tensor([10.0, 10.0]),
        goal_rel=torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]),
        phi_clip=2.0,
    )
    assert v.shape == (2, 110)
    want = torch.zeros(2, 110)
    want[0, 2] = want[1, 4] = 1.0
    want[0, 5 + 7] = 1.0
    want[:, 105] = torch.tensor([0.3, 1.0])
    want[:, 106] = torch.tensor([0.5, 2.0])
    want[:, 107:] = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    torch.testing.assert_close(v, want)


def test_view_points_yaw_aligned():
    """View cell (i, j) sits at ((i − 15.5)·r, (j − 15.5)·r) along heading / to the left."""
    pts = view_points(torch.tensor([[1.0, 2.0]]), torch.tensor([math.pi / 2]), 0.1, 32)
    # heading +y: forward offset adds to y, left offset subtracts from x.
    torch.testing.assert_close(pts[0, 31, 0], torch.tensor([1.0 + 1.55, 2.0 + 1.55]), atol=1e-5, rtol=0)
    torch.testing.assert_close(pts[0, 0, 31], torch.tensor([1.0 - 1.55, 2.0 - 1.55]), atol=1e-5, rtol=0)


def test_gt_maps_heights_and_goal_disk(pool):
    """GT height = terrain − foot (clipped, −clip off the tile); goal mask = centres in the 0.5 m disk."""
    tile = torch.tensor([0])
    xy = torch.tensor([[1.6, 1.5]])  # pillar starts 0.4 m ahead
    g = gt_maps(
        pool,
        tile,
        xy,
        torch.tensor([0.0]),
        torch.tensor([0.2]),
        torch.tensor([[1.6, 1.5]]),
        C.FINE,
        height_clip=2.0,
    )
    assert g.shape == (1, 2, 32, 32)
    # View cell (20, 15): forward 0.45, left −0.05 → (2.05, 1.45), on the pillar: 1.0 − 0.2.
    assert g[0, 0, 20, 15] == pytest.approx(0.8) and g[0, 0, 10, 15] == pytest.approx(-0.2)
    # Goal disk at the agent: centres at (m + ½, n + ½)·0.1 m with (m + ½)² + (n + ½)² ≤ 25. Per
    # quadrant, m = 0..4 admit n ≤ 4, 4, 3, 3, 1 → 5 + 5 + 4 + 4 + 2 = 20 cells; 80 in all.
    assert g[0, 1].sum() == 80
    far = gt_maps(
        pool,
        tile,
        torch.tensor([[0.2, 0.2]]),
        torch.tensor([math.pi]),
        torch.tensor([0.0]),
        torch.tensor([[3.0, 3.0]]),
        C.COARSE,
        height_clip=2.0,
    )
    assert far[0, 0, 0, 0] == -2.0  # far ahead (towards −x) is off the tile
    # Goal 2.8 m behind and 2.8 m right: cell (11, 11) has its centre at (2.9, 2.9), 0.14 m away;
    # the next centres (3.5, 2.9), (2.9, 3.5) are 0.51 m away.
    assert far[0, 1, 11, 11] == 1 and far[0, 1].sum() == 1


# -- reward --------------------------------------------------------------------------------------
def test_reward_terms_by_hand():
    """r = Δφ/φ* + 1[φ < 0.5] − 2.5·1[fall] − 0.002; shaping 0 where φ is inf."""
    prev = torch.tensor([5.0, 0.9, 3.0])
    now = torch.tensor([4.0, 0.4, math.inf])
    r = reward(prev, now, torch.tensor([10.0, 10.0, 10.0]), torch.tensor([False, False, True]))
    torch.testing.assert_close(r, torch.tensor([0.1 - 0.002, 0.05 + 1 - 0.002, -2.5 - 0.002]))


def test_progress_telescopes():
    """Σ progress over a path = (φ(x0) − φ(x_T))/φ*, whatever the path."""
    phis = torch.tensor([7.0, 6.5, 6.9, 4.0, 4.4, 1.0, 0.3])
    total = sum(progress(phis[k - 1 : k], phis[k : k + 1], torch.tensor([8.0])) for k in range(1, len(phis)))
    torch.testing.assert_close(total, torch.tensor([(7.0 - 0.3) / 8.0]))


def test_res_fixture_matches():
    """The hand-made tiles use the fixture resolution (guards the golden indices above)."""
    assert RES == 0.05


def test_config_validates_and_converts_variant():
    """A variant string becomes the enum; bad values raise naming the field."""
    from leap.learn.env import Variant

    assert cpu_test_config(variant="sweep").variant is Variant.SWEEP
    with pytest.raises(ValueError, match="variant"):
        cpu_test_config(variant="lazy")
    with pytest.raises(ValueError, match="initial_difficulty"):
        cpu_test_config(initial_difficulty=1.5)
    with pytest.raises(ValueError, match="goal_height_range"):
        cpu_test_config(goal_height_range=(0.2, 1.0))


def test_camera_frames_end_to_end_on_flat_ground(flat_tile):
    """Raycast through the env's pose chain on z = 0: tilt down sees the ground closer, pan left sees
    body-left points, and the top image row looks up (hand-computed hit points)."""
    from leap.camera import Intrinsics
    from leap.learn.env.camera import CameraRig
    from leap.learn.env.dynamics import body_attitude

    flat = TilePool.from_tiles([flat_tile], backend="numpy")
    tile = torch.zeros(3, dtype=torch.int64)
    xy = torch.tensor([[1.0, 1.5]] * 3)
    yaw = torch.tensor([0.0, 0.0, math.pi / 2])
    pan = torch.tensor([0.0, 0.0, 0.6])
    tilt = torch.tensor([-0.5, -0.8, -0.5])
    rot = body_attitude(flat, tile, xy, yaw)
    origin, cam = camera_pose(torch.cat([xy, torch.zeros(3, 1)], dim=1), rot, pan, tilt)
    goals = torch.tensor([[100.0, 100.0, 0.0, 0.5]] * 3)  # marker far away: terrain only
    axis = CameraRig(Intrinsics(width=1, height=1))  # one ray, along the optical axis
    t, _ = axis.raycast(flat.backend, flat.scene, tile, origin, cam, goals)
    # Camera 0.4 m above the ground: range 0.4/sin(−tilt); the hit lies 0.4/tan(−tilt) ahead of it.
    ranges = [0.4 / math.sin(0.5), 0.4 / math.sin(0.8), 0.4 / math.sin(0.5)]  # 0.8343, 0.5575, 0.8343 m
    torch.testing.assert_close(t[:, 0], torch.tensor(ranges))
    assert t[1, 0] < t[0, 0]  # looking further down sees the ground closer
    hit = origin + t[:, :1] * cam[:, :, 0]
    ahead = 0.4 / math.tan(0.5)  # 0.73203 m
    torch.testing.assert_close(hit[0], torch.tensor([1.3 + ahead, 1.5, 0.0]), atol=1e-4, rtol=0)
    # Heading +y, pan +0.6 rad (left): the hit is left of the heading, i.e. at world x < body x.
    expect = torch.tensor([1.0 - ahead * math.sin(0.6), 1.8 + ahead * math.cos(0.6), 0.0])
    torch.testing.assert_close(hit[2], expect, atol=1e-4, rtol=0)
    body_y = -(hit[2, 0] - xy[2, 0])  # body y axis = world −x at ψ = π/2
    assert body_y > 0.4
    # A level camera, 1 × 2 image: the top row's ray points up (no hit), the bottom row's down.
    rows = CameraRig(Intrinsics(width=1, height=2))
    level_o, level_r = camera_pose(torch.tensor([[1.0, 1.5, 0.0]]), rot[:1], torch.zeros(1), torch.zeros(1))
    t2, _ = rows.raycast(flat.backend, flat.scene, tile[:1], level_o, level_r, goals[:1])
    assert math.isinf(float(t2[0, 0])) and math.isfinite(float(t2[0, 1]))
