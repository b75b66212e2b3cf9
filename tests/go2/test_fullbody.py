"""Full-body navigation (§12, Table II): the Go2 in MuJoCo as NavEnv's body (leap.go2.fullbody)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from leap import constants as C
from leap.go2.env import EnvConfig as LocoEnvConfig
from leap.go2.env import LocoEnv
from leap.go2.fullbody import (
    FullBodyNavEnv,
    LocoPolicy,
    body_from_base,
    level_spawn,
    loco_proprio,
    run_layout,
    scan_heights,
    standing_base_height,
)
from leap.go2.model import HeightField
from leap.go2.policy import Actor
from leap.go2.rules import quat_to_matrix
from leap.go2.scan import actor_pattern, height_scan
from leap.learn.env import NavEnv, TilePool, cpu_test_config
from leap.learn.env.camera import camera_pose
from leap.learn.evaluate import Run

sys.path.insert(0, str(Path(__file__).parents[1] / "learn" / "env"))
from envtools import flat_heights, paint, solved_tile


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny tensors on a shared 2-core box: one intra-op thread (restored after)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _zero_loco() -> LocoPolicy:
    """π_loco whose action is always 0: the stand pose under the servos."""
    actor = Actor(66, 12, (8,))
    for p in actor.net.parameters():
        torch.nn.init.zeros_(p)
    return LocoPolicy(actor=actor.eval(), action_scale=0.25)


@pytest.fixture(scope="module")
def flat_pool() -> TilePool:
    """Flat 4 m × 3 m tile at 0.05 m, goal (3.5, 1.5), chain start (0.5, 1.5)."""
    tile = solved_tile(flat_heights(), goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])
    return TilePool.from_tiles([tile], backend="numpy")


def _env(pool: TilePool, n: int = 2, **kw) -> FullBodyNavEnv:
    cfg = cpu_test_config(num_envs=n, variant="active", initial_difficulty=1.0, curriculum_step=0.0)
    return FullBodyNavEnv(cfg, pool, tile=0, loco=kw.pop("loco", _zero_loco()), seed=3, nthread=0, **kw)


def test_body_frame_and_camera_of_a_pitched_base_by_hand():
    """Body origin = base − h0·R e_z and the camera at base + R·(0.3, 0, 0.4 − h0) for a 30° pitch."""
    th = math.radians(30.0)
    rot = np.array([[[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]]])
    xyz, yaw, r = body_from_base(np.array([[1.0, 2.0, 0.5]]), rot, 0.3)
    np.testing.assert_allclose(xyz, [[1.0 - 0.15, 2.0, 0.5 - 0.3 * math.cos(th)]], atol=1e-12)
    assert yaw.tolist() == [0.0] and np.array_equal(r, rot)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    origin, cam_rot = camera_pose(t(xyz), t(rot), t([0.0]), t([0.0]))
    # 1 + 0.3·cos30° + 0.1·sin30°, 2, 0.5 − 0.3·sin30° + 0.1·cos30°
    np.testing.assert_allclose(origin.numpy(), [[1.309808, 2.0, 0.436603]], atol=1e-6)
    np.testing.assert_allclose(cam_rot.numpy(), rot, atol=1e-7)  # gimbal at (0, 0)
    q = np.array([[math.cos(0.5 * 2.0), 0.0, 0.0, math.sin(0.5 * 2.0)]])  # yaw 2 rad, level
    assert body_from_base(np.zeros((1, 3)), quat_to_matrix(q), 0.3)[1][0] == pytest.approx(2.0, abs=1e-12)


def test_perception_equals_navenv_at_the_go2_pose(flat_pool):
    """After a step, pose = the MuJoCo base pose's body frame, and the observation (depth → beliefs,
    robot state, GT maps) is bit-identical to NavEnv's at that xy, yaw, z and attitude."""
    env = _env(flat_pool)
    env.reset()
    spawn = {k: getattr(env, k).clone() for k in ("xy", "yaw", "z", "rot", "marker_z", "budget")}
    g = torch.Generator().manual_seed(0)
    actions = torch.randn(2, 4, generator=g)
    _, _, _, _, info = env.step(actions)
    assert not info["done"].any()
    xyz, yaw, rot = env.body_pose()
    # robot state: the speed along the mid-step heading and the yaw rate the Go2 produced (§9)
    dyaw = (yaw - spawn["yaw"].double().numpy() + math.pi) % (2 * math.pi) - math.pi
    mid = spawn["yaw"].double().numpy() + 0.5 * dyaw
    d = xyz[:, :2] - spawn["xy"].double().numpy()
    speed = (d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)) / 0.1
    np.testing.assert_allclose(env.history[:, 0, 4].numpy(), speed, atol=1e-4)
    np.testing.assert_allclose(env.history[:, 0, 5].numpy(), dyaw / 0.1, atol=1e-4)
    assert (env.actuation.u[:, 1] - env.history[:, 0, 5]).abs().min() > 1e-2  # not the command
    np.testing.assert_allclose(env.xy.numpy(), xyz[:, :2], atol=1e-6)
    np.testing.assert_allclose(env.z.numpy(), xyz[:, 2], atol=1e-6)
    np.testing.assert_allclose(env.yaw.numpy(), yaw, atol=1e-6)
    np.testing.assert_allclose(env.rot.numpy(), rot, atol=1e-6)
    origin, _ = camera_pose(torch.cat([env.xy, env.z[:, None]], 1), env.rot, env.pan, env.tilt)
    base = env.sim.qpos[:, :3] + np.einsum("nij,j->ni", rot, [0.3, 0.0, 0.4 - env.base_height])
    np.testing.assert_allclose(origin.numpy(), base, atol=1e-5)  # rigidly on the trunk
    ref = NavEnv(env.cfg, flat_pool, seed=3, tile_assignment=torch.zeros(2, dtype=torch.int64))
    ref.reset()  # NavEnv's spawns and randomisation (same seed and draws), and first image
    for k, v in spawn.items():
        assert torch.equal(getattr(ref, k), v), k
    assert torch.equal(ref.actuation.alpha, env.actuation.alpha)
    for k in ("xy", "yaw", "z", "rot", "pan", "tilt", "gimbal_rates", "history", "t", "phi"):
        setattr(ref, k, getattr(env, k).clone())
    ref._sense(None)
    want = ref._observe(None)
    for k, v in info["final_obs"].items():
        assert torch.equal(v, want[k]), k


def test_scan_fallback_rules_on_a_hand_made_belief():
    """Observed cells read S1/n; unobserved ones the lowest known height of the scan; points within
    1 m of the spawn the ground truth; a scan with nothing known reads the foot level."""
    r, size = 0.1, C.FINE.grid
    stats = np.zeros((2, 5, size, size), np.float32)
    origin = np.zeros((2, 2), np.int32)
    stats[0, 0, 10, 10], stats[0, 1, 10, 10] = 2.0, 0.6  # cell (10, 10): 0.3 m
    stats[0, 0, 10, 12], stats[0, 1, 10, 12] = 0.5, -0.25  # cell (12, 10): −0.5 m
    stats[0, 0, 10, 14], stats[0, 1, 10, 14] = 1e-4, 5e-4  # below the observed threshold
    stats[0, 0, 10, 40], stats[0, 1, 10, 40] = 1.0, 0.3  # observed, but within 1 m of the spawn
    truth = HeightField(heights=np.full((50, 80), 0.2), resolution=r)
    pts = np.array(
        [
            [(1.05, 1.05), (1.25, 1.05), (1.45, 1.05), (9.0, 1.05), (4.05, 1.05), (4.0, 2.0), (4.0, 2.05)],
            [(1.05, 1.05), (1.25, 1.05), (1.45, 1.05), (9.0, 1.05), (2.0, 2.0), (2.0, 2.0), (2.0, 2.0)],
        ]
    )
    spawn = np.array([[4.0, 1.0], [4.0, 1.0]])
    got = scan_heights(stats, origin, pts, truth=truth, spawn_xy=spawn, foot_z=np.array([0.0, 0.07]))
    # env 0: 0.3, −0.5 observed; 1.45 unobserved and 9.0 off the grid → lowest known −0.5;
    # (4.05, 1.05) observed 0.3 but 0.07 m from the spawn → truth 0.2; (4.0, 2.0) exactly 1 m → 0.2;
    # (4.0, 2.05) 1.05 m away and unobserved → −0.5.
    np.testing.assert_allclose(got[0], [0.3, -0.5, -0.5, -0.5, 0.2, 0.2, -0.5], atol=1e-6)
    np.testing.assert_allclose(got[1], [0.07] * 7, atol=1e-12)  # nothing known: the foot level
    all_gt = scan_heights(stats, origin, pts, truth=truth, spawn_xy=spawn, foot_z=np.zeros(2), all_truth=True)
    np.testing.assert_allclose(all_gt, 0.2)


def test_gt_variant_scan_is_locoenvs_scan_of_the_terrain(flat_pool):
    """With the scan read from the ground truth (the GT variant), π_loco's 66-vector equals LocoEnv's
    construction: proprioception, command, then clip(h − (z_base − z_nominal), ±1)."""
    env = _env(flat_pool, scan_from_truth=True)
    env.reset()
    env.step(torch.zeros(2, 4))
    cmd = np.array([[0.8, 0.5], [-0.2, -1.0]])
    fine = env.beliefs["fine"]
    obs = env.loco_observation(cmd, (fine.stats, fine.origin), env.z.double().numpy())
    qpos = env.sim.qpos
    yaw = np.arctan2(*quat_to_matrix(qpos[:, 3:7])[:, [1, 0], 0].T)
    want = height_scan(env.field, qpos[:, :3], yaw, actor_pattern(cmd), nominal_height=env.nominal_height)
    np.testing.assert_allclose(obs[:, 47:], want, atol=1e-6)
    np.testing.assert_allclose(obs[:, 45:47], cmd, atol=1e-7)


def test_proprioception_equals_locoenvs():
    """loco_proprio of a LocoEnv state equals the first 47 entries of LocoEnv's own observation."""
    field = HeightField(heights=np.zeros((40, 40)), resolution=0.1, origin=(-2.0, -2.0))
    env = LocoEnv(
        LocoEnvConfig(num_envs=2, nthread=0), terrain=field, fixed_command=(0.5, 0.3), spawn=(0, 0, 0.4)
    )
    obs, *_ = env.step(torch.as_tensor(np.random.default_rng(0).normal(size=(2, 12))))
    got = loco_proprio(env.sim.qpos, env.sim.qvel, env.action.numpy(), env.command.numpy()).astype(np.float32)
    np.testing.assert_allclose(got, obs[:, :47].numpy(), atol=1e-6)
    env.close()


def test_five_loco_steps_track_the_clipped_command(flat_pool):
    """One navigation step runs π_loco 5 times (50 Hz) on the command clipped to its training range."""
    seen = []

    class Recorder(torch.nn.Module):
        def forward(self, obs):
            seen.append(obs[:, 45:47].clone())
            return torch.zeros(obs.shape[0], 12)

    env = _env(flat_pool, loco=LocoPolicy(actor=Recorder()))
    env.reset()
    env._advance_body(torch.tensor([[3.0, -4.0], [-1.0, 0.5]]))
    assert len(seen) == 5
    for c in seen:
        np.testing.assert_allclose(c.numpy(), [[C.V_MAX, -C.YAW_RATE_MAX], [C.V_MIN, 0.5]], atol=1e-7)


def test_flipped_robot_is_a_fall_that_ends_the_episode(flat_pool):
    """An upside-down Go2 is a §12 fall: the episode ends (not out of the tile) and it is respawned upright."""
    env = _env(flat_pool)
    env.reset()
    q = env.sim.qpos.copy()
    q[1, 3:7] = [0.0, 1.0, 0.0, 0.0]  # rotated 180° about x
    env.sim.set_state(np.array([1]), q[1:], np.zeros((1, 18)))
    _, rew, term, _, info = env.step(torch.zeros(2, 4))
    assert info["fall"].tolist() == [False, True] and term.tolist() == [False, True]
    assert not info["out_of_tile"][1] and not info["success"][1]
    assert rew[1] < rew[0]  # the −2.5 fall penalty (§9)
    assert env.fall_cause[0] is None and env.fall_cause[1].split("+")[0] == "tilt"
    assert env.t.tolist() == [1, 0]
    up = quat_to_matrix(env.sim.qpos[1:2, 3:7])[0, :, 2]
    assert up[2] == pytest.approx(1.0)  # respawned level
    assert env.sim.qpos[1, 2] == pytest.approx(0.0 + env.nominal_height + 0.02)


def test_fall_cause_names_what_ended_the_episode():
    """Tilt and base contact are named (both when both happened), a diverged state too; leaving the
    tile is the cause only when nothing else was; no fall is None."""
    from leap.go2.fullbody import fall_cause

    assert fall_cause(False, False, False, False) is None
    assert fall_cause(True, False, False, False) == "tilt"
    assert fall_cause(False, True, False, True) == "base_contact"
    assert fall_cause(True, True, False, False) == "tilt+base_contact"
    assert fall_cause(False, False, False, True) == "out_of_tile"
    assert fall_cause(False, False, True, False) == "diverged"


def test_goal_next_to_the_spawn_ends_with_success():
    """Spawned 0.2 m from the goal (φ < 0.5 m), the first step is a success after 0.1 s."""
    tile = solved_tile(flat_heights(), goal_xy=(3.5, 1.5), chain=[(3.3, 1.5), (3.5, 1.5)])
    pool = TilePool.from_tiles([tile], backend="numpy")

    class Still:
        def reset(self, env, mask):
            pass

        def act(self, env, obs):
            return torch.zeros(env.num_envs, 4)

    run = Run(
        name="active", seed=0, env=cpu_test_config(variant="active"), resolution=0.05, make_controller=Still
    )
    out = run_layout(
        run, pool, 0, [("pillars", 7, 0), ("pillars", 7, 1)], loco=_zero_loco(), seed=1, nthread=0
    )
    assert [o["outcome"] for o in out] == ["success", "success"]
    assert [o["time_to_goal"] for o in out] == [0.1, 0.1] and [o["steps"] for o in out] == [1, 1]
    assert [o["episode"] for o in out] == [0, 1] and out[0]["spawn_xy"] == [3.3, 1.5]


def test_standing_base_height_is_below_the_keyframe():
    """The servo-held stand settles between 0.25 m and the keyframe's 0.335 m (docs/go2.md: ≈ 0.29)."""
    assert 0.25 < standing_base_height() < 0.335


def test_cli_help_lists_eval_nav(capsys):
    """`leap-go2 --help` lists eval-nav next to the existing subcommands."""
    from leap.go2.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert all(k in out for k in ("train-loco", "eval-loco", "eval-nav"))


def test_cli_tiny_eval_nav_writes_its_json(tmp_path, capsys):
    """A 2-step, 1-layout, 1-episode run of the shipped active policy writes table.md and results.json."""
    from leap.go2.cli import main

    main(
        [
            "eval-nav",
            "--checkpoint",
            "shipped:active",
            "--layouts",
            "1",
            "--episodes",
            "1",
            "--families",
            "islands",
            "--max-steps",
            "2",
            "--difficulty",
            "0.25",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["config"]["difficulty"] == 0.25
    assert doc["heldout_seeds"] == [C.HELDOUT_SEED_OFFSET]
    (ep,) = doc["episodes"]
    assert ep["method"] == "active" and ep["family"] == "islands" and ep["capped"] and ep["timeout"]
    assert ep["steps"] == 2 and ep["fall_cause"] is None  # capped, not fallen
    assert doc["summary"]["active"]["families"]["islands"]["timeout"] == [100.0, 0.0]
    assert "| `islands` |" in (tmp_path / "table.md").read_text()


def test_cli_eval_nav_sweeps_difficulties(tmp_path, capsys):
    """Several --difficulty values run into <out>/d<d>/ and robustness.md holds one row per d."""
    from leap.go2.cli import main

    argv = ["eval-nav", "--checkpoint", "shipped:active", "--layouts", "1", "--episodes", "1"]
    argv += ["--families", "islands", "--max-steps", "2", "--quiet", "--out", str(tmp_path)]
    main([*argv, "--difficulty", "0.1", "0.3"])
    for d in ("0.1", "0.3"):
        doc = json.loads((tmp_path / f"d{d}" / "results.json").read_text())
        assert doc["config"]["difficulty"] == float(d)
    rows = [r for r in (tmp_path / "robustness.md").read_text().splitlines() if r.startswith("| 0.")]
    assert rows == ["| 0.1 | 0 (0 / 100) |", "| 0.3 | 0 (0 / 100) |"]  # capped at 2 steps: timeouts
    assert "robustness:" in capsys.readouterr().out


def test_workers_give_the_same_outcomes_as_one_process():
    """Layout batches in 2 spawned processes give exactly the serial outcomes, in the same order."""
    from leap.go2.fullbody import FullBodyEvalConfig, LocoPolicy, evaluate_fullbody
    from leap.learn.evaluate import load_policy_run

    runs = [load_policy_run("shipped:active"), load_policy_run("shipped:passive")]
    loco = LocoPolicy.load()
    cfg = FullBodyEvalConfig(families=("islands",), layouts=2, episodes=2, difficulty=0.1, max_steps=4)
    serial = evaluate_fullbody(runs, cfg, loco=loco)
    parallel = evaluate_fullbody(runs, replace(cfg, workers=2), loco=loco)
    assert len(serial) == 8 and parallel == serial
    with pytest.raises(ValueError, match="workers"):
        FullBodyEvalConfig(workers=0)


def test_robustness_table_needs_the_same_variants_at_every_d():
    """One row per d with the mean success (fall / timeout); variants that differ between rows or
    an empty sweep are refused."""
    from leap.go2.fullbody import robustness_table

    def summary(*names):
        cell = {"success": [50.0, 0.0], "fall": [25.0, 0.0], "timeout": [25.0, 0.0]}
        return {n: {"families": {"mean": cell}} for n in names}

    table = robustness_table([(0.1, summary("passive", "active")), (0.2, summary("passive", "active"))])
    assert "| 0.2 | 50 (25 / 25) | 50 (25 / 25) |" in table
    with pytest.raises(ValueError, match="same variants"):
        robustness_table([(0.1, summary("passive")), (0.2, summary("active"))])
    with pytest.raises(ValueError, match="at least one"):
        robustness_table([])


def test_cli_eval_nav_rejects_a_difficulty_outside_0_1(tmp_path, capsys):
    """A spawn distance outside [0, 1] is a clean CLI error (exit 2) naming the argument, and writes nothing."""
    from leap.go2.cli import main

    with pytest.raises(SystemExit) as e:
        main(["eval-nav", "--difficulty", "1.5", "--layouts", "1", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert "difficulty must lie in [0, 1], got 1.5" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _ledge_field() -> HeightField:
    """4 m × 3 m at 0.05 m with a 0.29 m plateau for x ≥ 2 m (the islands spawn's ledge)."""
    h = flat_heights()
    paint(h, 2.0, 4.0, 0.0, 3.0, 0.29)
    return HeightField(heights=h.astype(np.float64), resolution=0.05)


def test_level_spawn_moves_off_a_ledge_edge_to_the_nearest_level_place():
    """Footprint ±0.3 m: from x = 2.01 (on the edge) the nearest level places are x = 2.31 (plateau, 0.30 m)
    and x = 1.66 (below, 0.35 m); level spawns stay, out-of-reach ones too; `allowed` is honoured."""
    field = _ledge_field()
    got = level_spawn(field, np.array([[2.01, 1.5], [1.0, 1.5], [3.0, 1.5]]))
    np.testing.assert_allclose(got, [[2.31, 1.5], [1.0, 1.5], [3.0, 1.5]], atol=1e-9)
    low = level_spawn(field, np.array([[2.01, 1.5]]), allowed=lambda c: c[:, 0] < 2.0)
    np.testing.assert_allclose(low, [[1.66, 1.5]], atol=1e-9)
    stay = level_spawn(field, np.array([[2.01, 1.5]]), search=0.2)
    np.testing.assert_allclose(stay, [[2.01, 1.5]])
    with pytest.raises(ValueError, match="xy must have shape"):
        level_spawn(field, np.zeros(2))
    with pytest.raises(ValueError, match="tolerance"):
        level_spawn(field, np.zeros((1, 2)), tolerance=-1.0)


def test_fullbody_env_spawns_the_go2_on_level_ground():
    """A chain starting on the ledge edge: NavEnv's state (xy, z, φ0) and the Go2 start at the level place."""
    h = flat_heights()
    paint(h, 2.0, 4.0, 0.0, 3.0, 0.29)
    tile = solved_tile(h, goal_xy=(3.5, 1.5), chain=[(2.01, 1.5), (3.5, 1.5)])
    pool = TilePool.from_tiles([tile], backend="numpy")
    env = _env(pool)
    try:
        env.reset()
        xy = env.xy.double().numpy()
        np.testing.assert_allclose(xy, [[2.31, 1.5]] * 2, atol=1e-5)
        np.testing.assert_allclose(env.spawn_xy, xy)
        np.testing.assert_allclose(env.z.numpy(), 0.29, atol=1e-6)
        np.testing.assert_allclose(env.phi0.numpy(), pool.phi_at(env.tile, env.xy).numpy())
        np.testing.assert_allclose(env.sim.qpos[:, :2], xy, atol=1e-6)
    finally:
        env.close()
