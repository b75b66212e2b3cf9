"""Tests of the scripted chain-planner baseline (``leap.learn.planner``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.env import NavEnv, TilePool, cpu_test_config
from leap.learn.env.dynamics import squash_actions
from leap.learn.planner import ChainPlanner, PlannerConfig, inverse_squash

pytestmark = pytest.mark.usefixtures("single_thread")  # conftest.py


@pytest.fixture(scope="module")
def decoys_tile(tmp_path_factory):
    """One held-out decoys layout solved at 0.1 m in a private cache."""
    from leap.terrain.cache import load_or_solve

    return load_or_solve(
        "decoys", C.HELDOUT_SEED_OFFSET, resolution=0.1, cache_dir=tmp_path_factory.mktemp("tiles")
    )


def _tool(name: str):
    """The module of ``tools/<name>.py`` (the tools are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"{name}_tool", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def test_inverse_squash_round_trips_commands():
    """squash(inverse_squash(c)) == c inside the ranges; out-of-range commands saturate finitely."""
    c = torch.tensor([[0.6, 0.0, 0.0, 0.0], [1.2, -1.0, 0.45, -0.8], [-0.2, 1.4, -0.89, 0.3]])
    assert torch.allclose(squash_actions(inverse_squash(c)), c, atol=1e-5)
    # mid-range: v = 0.6 m/s is the centre of [−0.3, 1.5] → raw 0 (hand-computed)
    assert inverse_squash(c)[0].abs().max() < 1e-6
    big = inverse_squash(torch.tensor([[9.0, -9.0, 9.0, -9.0]]))
    assert torch.isfinite(big).all()
    assert torch.allclose(big.abs(), torch.full((1, 4), math.atanh(0.999)), atol=1e-4)


def test_inverse_squash_rejects_bad_shape():
    """A command that is not (N, 4) is refused with a message naming it."""
    with pytest.raises(ValueError, match="command"):
        inverse_squash(torch.zeros(3))


def test_config_validation():
    """Unknown or oracle gaze modes and non-positive gains are refused."""
    with pytest.raises(ValueError, match="gaze"):
        PlannerConfig(gaze="gt")
    with pytest.raises(ValueError, match="gaze"):
        PlannerConfig(gaze="stare")
    with pytest.raises(ValueError, match="lookahead"):
        PlannerConfig(lookahead=0.0)
    with pytest.raises(ValueError, match="speed"):
        PlannerConfig(speed=2.0)
    with pytest.raises(ValueError, match="caution_speed"):
        PlannerConfig(caution_speed=1.5)
    assert ChainPlanner(PlannerConfig(gaze="sweep")).name == "planner-sweep"


def test_act_before_reset_is_an_error(decoys_tile):
    """act() without reset() after env.reset() raises instead of steering from stale progress."""
    env = NavEnv(cpu_test_config(num_envs=2, camera=Intrinsics(width=8, height=6)), [decoys_tile], seed=0)
    env.reset()
    with pytest.raises(RuntimeError, match="reset"):
        ChainPlanner().act(env)


def test_planner_reaches_the_goal_from_a_near_spawn(decoys_tile):
    """From d = 0.2 on a held-out decoys tile, all 3 planner episodes succeed (no fall, no timeout)."""
    cfg = cpu_test_config(
        num_envs=3,
        camera=Intrinsics(width=8, height=6),
        initial_difficulty=0.2,
        curriculum_step=0.0,
        variant="passive",
    )
    env = NavEnv(cfg, TilePool.from_tiles([decoys_tile]), seed=1)
    obs = env.reset()
    planner = ChainPlanner()
    planner.reset(env, torch.ones(3, dtype=torch.bool))
    done = torch.zeros(3, dtype=torch.bool)
    success = torch.zeros(3, dtype=torch.bool)
    for _ in range(200):
        obs, _, _, _, info = env.step(planner.act(env, obs))
        success |= info["success"] & ~done
        assert not bool((info["fall"] & ~done).any())
        done |= info["done"]
        planner.reset(env, info["done"])
        if bool(done.all()):
            break
    assert bool(success.all())


def test_active_gaze_looks_toward_the_path(decoys_tile):
    """The active heuristic pans toward the look-ahead point: after turning the body away from the
    path, the pan rate command has the sign of the bearing error; passive sends zero camera rates."""
    cfg = cpu_test_config(
        num_envs=1,
        camera=Intrinsics(width=8, height=6),
        initial_difficulty=1.0,
        curriculum_step=0.0,
        variant="active",
    )
    env = NavEnv(cfg, [decoys_tile], seed=0)
    env.reset()
    planner = ChainPlanner(PlannerConfig(gaze="active"))
    planner.reset(env, torch.ones(1, dtype=torch.bool))
    target = planner._point_at(env, planner.progress + planner.config.look_ahead)
    bearing = math.atan2(float(target[0, 1] - env.xy[0, 1]), float(target[0, 0] - env.xy[0, 0]))
    env.yaw = torch.tensor([bearing - 0.5])  # path is 0.5 rad to the left of the heading
    raw = planner.act(env)
    pan_rate = squash_actions(raw)[0, 2]
    assert pan_rate > 0.5  # (0.5 rad − 0)/0.1 s clipped to 0.9 rad/s
    passive = ChainPlanner(PlannerConfig(gaze="passive"))
    passive.reset(env, torch.ones(1, dtype=torch.bool))
    assert torch.equal(squash_actions(passive.act(env))[0, 2:], torch.zeros(2))


def test_planner_noise_tool_reports_outcome_shares(tmp_path, monkeypatch):
    """tools/planner_noise.py: one episode per row, shares that sum to one per σ, and the noiseless
    planner reaches a near goal."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    tool = _tool("planner_noise")
    shares = tool.noisy_planner_outcomes("bridges", 0.1, [0.0, 1.0], 1, 2, resolution=0.1, backend="numpy")
    assert sorted(shares) == [0.0, 1.0]
    for v in shares.values():
        assert sum(v.values()) == pytest.approx(1.0) and set(v) == {"success", "fall", "timeout"}
    assert shares[0.0]["success"] == 1.0
    with pytest.raises(SystemExit):
        tool.main(["--difficulty", "2"])


def test_chain_narrows_tool_finds_both_moat_crossings_of_islands(tmp_path, monkeypatch):
    """tools/chain_narrows.py: an islands chain runs over two narrow planks, one near the goal and
    one near the spawn (docs/training.md, "Where the curricula stop"); a wide clearance makes the
    whole chain one span and a bad clearance is refused."""
    from leap.terrain.cache import load_or_solve

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    tool = _tool("chain_narrows")
    solved = load_or_solve("islands", 0, resolution=0.1, backend="numpy")
    spans = tool.narrow_spans(solved, 0.25)  # at 0.1 m the distances come in steps of 0.1 m
    assert len(spans) == 2
    (near_lo, near_hi), (far_lo, far_hi) = spans
    assert 0.0 < near_lo < near_hi < 0.35 and 0.65 < far_lo < far_hi < 1.0
    assert tool.narrow_spans(solved, 100.0) == [(0.0, 1.0)]
    with pytest.raises(ValueError, match="clearance"):
        tool.narrow_spans(solved, 0.0)
    with pytest.raises(SystemExit):
        tool.main(["--clearance", "-1"])


def test_crossing_sight_tool_records_each_episode(tmp_path, monkeypatch):
    """tools/crossing_sight.py: one record per episode with its outcome, the closest approach to the
    crossing's outer end, and whether the plank entered either belief map; a capped episode is a
    timeout; bad arguments are refused."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    tool = _tool("crossing_sight")
    records = tool.crossing_sight(
        "shipped:active", "islands", 0.12, 1, 2, seed_offset=0, clearance=0.25, backend="numpy", max_steps=3
    )
    assert len(records) == 2
    for r in records:
        assert r["has_crossing"] and r["outcome"] in ("success", "fall", "timeout")
        assert math.isfinite(r["closest_to_crossing_end"]) and r["steps"] <= 3
        assert r["first_seen_fine"] in (None, 0, 1, 2)
    stats = tool.summary(records)
    assert sum(s["episodes"] for s in stats.values()) == 2
    with pytest.raises(SystemExit):
        tool.main(["--difficulty", "1.5"])


def test_crossing_sight_reads_the_stored_cell_of_each_point():
    """The evidence of a set of points is the largest decayed count n of the stored cells holding
    them (world cell floor(p / r) minus the grid's origin); points off the grid read 0."""
    from leap.api import BeliefState

    tool = _tool("crossing_sight")
    stats = torch.zeros(2, 5, 48, 48)
    stats[1, 0, 7, 3] = 0.8  # env 1, row iy = 7, column ix = 3 (n, channel 0)
    stats[1, 1, 7, 3] = 5.0  # S1 is not evidence
    state = BeliefState(scale=C.FINE, stats=stats, origin=torch.tensor([[0, 0], [10, 20]], dtype=torch.int32))
    inside = np.array(
        [[1.35, 2.75], [0.0, 0.0]]
    )  # world cell (13, 27) = stored (3, 7); the other off the grid
    assert tool._evidence(state, 1, inside, 0.1) == pytest.approx(0.8)
    assert tool._evidence(state, 0, inside, 0.1) == 0.0
    assert tool._evidence(state, 1, np.array([[-5.0, -5.0]]), 0.1) == 0.0
