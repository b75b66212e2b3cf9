"""Episode rules of the π_loco environment: the command mix, the terrain curriculum (command odometry,
the row-change rule) and their wiring in LocoEnv on both simulators."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
import torch

from leap.go2.env import EnvConfig, LocoEnv
from leap.go2.rules import CURRICULUM_MIN_WALK, advance_command_odometry, curriculum_moves, env_kinds
from leap.go2.terrain import KINDS, TerrainConfig

needs_mujoco_warp = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_warp") is None, reason="needs mujoco_warp (the mujoco-warp extra)"
)
TERRAIN = TerrainConfig(levels=3, patch=4.0, resolution=0.1, jitter=0.0)


def _integrate(command: np.ndarray, seconds: float, dt: float = 0.02) -> np.ndarray:
    odom = np.zeros((len(command), 3))
    for _ in range(round(seconds / dt)):
        odom = advance_command_odometry(odom, command, dt)
    return odom


def test_command_odometry_straight_arc_and_circle():
    """v t on a straight line; the exact chord 2 (v/ω) sin(ωt/2) on an arc; back at the start after 2π/ω."""
    cmd = np.array([[1.0, 0.0], [1.0, 1.5], [-0.3, 0.0], [0.0, 1.0]])
    t = 2.0
    odom = _integrate(cmd, t)
    np.testing.assert_allclose(odom[0], [2.0, 0.0, 0.0], atol=1e-12)
    chord = 2 * (1.0 / 1.5) * math.sin(1.5 * t / 2)
    assert np.linalg.norm(odom[1, :2]) == pytest.approx(chord, abs=1e-12)
    assert odom[1, 2] == pytest.approx(3.0)
    np.testing.assert_allclose(odom[2], [-0.6, 0.0, 0.0], atol=1e-12)  # backwards
    np.testing.assert_allclose(odom[3], [0.0, 0.0, 2.0], atol=1e-12)  # turning on the spot goes nowhere
    full = _integrate(np.array([[1.0, 2 * math.pi / 4.0]]), 4.0)  # one full circle
    assert np.linalg.norm(full[0, :2]) < 1e-12
    # the torch path computes the same
    got = advance_command_odometry(torch.zeros(4, 3, dtype=torch.float64), torch.as_tensor(cmd), 0.02)
    np.testing.assert_allclose(got.numpy(), advance_command_odometry(np.zeros((4, 3)), cmd, 0.02))


def test_curriculum_moves_rule():
    """Up: no fall, ≥ 1 m and ≥ min(½ patch, ¾ commanded); down: < ½ commanded; never both."""
    patch = 6.0
    walked = np.array([2.9, 3.1, 0.9, 2.0, 1.0, 0.5, 0.0, 3.5, 1.6])
    commanded = np.array([4.0, 20.0, 1.0, 2.5, 2.5, 0.2, 0.0, 3.0, 4.0])
    fell = np.array([False, False, False, False, False, False, False, True, False])
    up, down = curriculum_moves(walked, commanded, fell, patch)
    #         ¾·4=3>2.9  ½patch  <1 m   2≥1.875  1<1.25  <1 m   stand  fell   1.6<3, but ≥ 2
    np.testing.assert_array_equal(up, [False, True, False, True, False, False, False, False, False])
    np.testing.assert_array_equal(down, [False, False, False, False, True, False, False, False, True])
    assert not (up & down).any()
    u2, d2 = curriculum_moves(*(torch.as_tensor(x) for x in (walked, commanded, fell)), patch)
    np.testing.assert_array_equal(u2.numpy(), up)
    np.testing.assert_array_equal(d2.numpy(), down)


def _walk_and_reset(env, walked: np.ndarray, commanded: np.ndarray, fell: np.ndarray) -> np.ndarray:
    """Put each robot ``walked`` m from its spawn with ``commanded`` m of command odometry, then reset all."""
    env.level = torch.full_like(env.level, 1)
    spawn = env.spawn_xy.cpu().numpy()
    q = env.sim.qpos.copy()
    q[:, 0] = spawn[:, 0] + walked
    q[:, 1] = spawn[:, 1]
    env.sim.set_state(np.arange(len(walked)), q, np.zeros((len(walked), 18)))
    odom = np.zeros((len(walked), 3))
    odom[:, 1] = commanded
    env.command_odom = torch.as_tensor(odom, dtype=env.dtype, device=env.device)
    env._fell = torch.as_tensor(fell, device=env.device)
    env.reset_envs(torch.ones(len(walked), dtype=torch.bool, device=env.device))
    level, odom_after = env.level.cpu().numpy(), env.command_odom.cpu().numpy()
    assert (odom_after == 0).all()
    return level


CASES = (
    np.array([1.5, 0.2, 1.5, 0.6]),  # walked [m]
    np.array([1.8, 1.8, 1.8, 0.4]),  # commanded [m]
    np.array([False, False, True, False]),
)
EXPECTED = [2, 0, 1, 1]  # up; down; fell (neither: 1.5 ≥ 0.9); too short to count (neither)


def test_loco_env_moves_rows_on_reset():
    """LocoEnv (CpuSim): the rows of reset envs follow curriculum_moves; step() integrates the command odometry."""
    env = LocoEnv(EnvConfig(num_envs=4, nthread=1, terrain=TERRAIN, seed=1))
    try:
        np.testing.assert_array_equal(_walk_and_reset(env, *CASES), EXPECTED)
        np.testing.assert_array_equal(env.kind.numpy(), env_kinds(4))  # fixed_kinds: the rows stay per kind
        assert CURRICULUM_MIN_WALK <= CASES[0][0]
        cmd = env.command.clone()
        env.step(torch.zeros(4, 12))
        want = advance_command_odometry(torch.zeros(4, 3, dtype=torch.float64), cmd, env.dt)
        torch.testing.assert_close(env.command_odom, want)
    finally:
        env.close()


@pytest.mark.heavy
@needs_mujoco_warp
def test_warp_env_moves_rows_on_reset():
    """LocoEnv on MuJoCo Warp applies the same rule (warp:cpu)."""
    env = LocoEnv(EnvConfig(num_envs=4, device="warp:cpu", terrain=TERRAIN, seed=1))
    try:
        np.testing.assert_array_equal(_walk_and_reset(env, *CASES), EXPECTED)
        np.testing.assert_array_equal(env.kind.cpu().numpy(), env_kinds(4))
        cmd = env.command.clone()
        env.step(torch.zeros(4, 12))
        want = advance_command_odometry(torch.zeros(4, 3, device=env.device), cmd, env.dt)
        torch.testing.assert_close(env.command_odom, want)
    finally:
        env.close()


def test_env_kinds_are_contiguous_equal_blocks():
    """Env i keeps kind ⌊i · 4 / N⌋: contiguous blocks whose sizes differ by at most one."""
    np.testing.assert_array_equal(env_kinds(4), [0, 1, 2, 3])
    np.testing.assert_array_equal(env_kinds(10), [0, 0, 0, 1, 1, 2, 2, 2, 3, 3])
    for n in (1, 3, 7, 64, 4097):
        k = env_kinds(n)
        counts = np.bincount(k, minlength=len(KINDS))
        assert (np.diff(k) >= 0).all() and counts.max() - counts.min() <= 1 and k.max() < len(KINDS)


def test_mixed_kinds_draw_a_kind_at_every_reset():
    """fixed_kinds=False (the shipped policy's training): each reset draws the kind anew."""
    env = LocoEnv(EnvConfig(num_envs=8, nthread=1, terrain=TERRAIN, seed=2, fixed_kinds=False))
    try:
        seen = [env.kind.numpy().copy()]
        for _ in range(5):
            env.reset_envs(torch.ones(8, dtype=torch.bool))
            seen.append(env.kind.numpy().copy())
        seen = np.stack(seen)
        assert (seen != seen[0]).any(axis=0).sum() >= 6  # almost every env changed kind at some reset
    finally:
        env.close()
    fixed = LocoEnv(EnvConfig(num_envs=8, nthread=1, terrain=TERRAIN, seed=2))
    try:
        for _ in range(5):
            fixed.reset_envs(torch.ones(8, dtype=torch.bool))
        np.testing.assert_array_equal(fixed.kind.numpy(), env_kinds(8))
    finally:
        fixed.close()


def _command_mix(env, draws: int) -> np.ndarray:
    out = []
    for _ in range(draws):
        env._sample_commands(torch.ones(env.cfg.num_envs, dtype=torch.bool, device=env.device))
        out.append(env.command.cpu().numpy().copy())
    return np.concatenate(out)


def _check_mix(cmd: np.ndarray) -> None:
    still = (cmd == 0).all(axis=1)
    turn = (cmd[:, 0] == 0) & (cmd[:, 1] != 0)
    assert still.mean() == pytest.approx(0.1, abs=0.02) and turn.mean() == pytest.approx(0.1, abs=0.02)
    moving = cmd[~still & ~turn]
    assert moving[:, 0].min() >= -0.3 and moving[:, 0].max() <= 1.5 and np.abs(cmd[:, 1]).max() <= 1.5
    assert np.abs(cmd[turn, 1]).mean() == pytest.approx(0.75, abs=0.1)  # ψ̇ ~ U[±1.5] on the spot too
    # 10 % backward draws on U[−0.3, −0.15] on top of the uniform draw's 8 % share of that band (70 %
    # of draws are uniform over 1.8 m/s): 10 + 70 · 0.15 / 1.8 = 15.8 %; above −0.15 only the uniform.
    band = (cmd[:, 0] >= -0.3) & (cmd[:, 0] <= -0.15)
    assert band.mean() == pytest.approx(0.1 + 0.7 * 0.15 / 1.8, abs=0.02)
    upper = (cmd[:, 0] > -0.15) & (cmd[:, 0] < 0)
    assert upper.mean() == pytest.approx(0.7 * 0.15 / 1.8, abs=0.015)
    assert np.abs(cmd[band, 1]).mean() == pytest.approx(0.75, abs=0.1)  # backwards with any yaw rate


def test_command_mix_stands_turns_and_walks():
    """10 % zero commands, 10 % turning on the spot (v = 0), 10 % backwards (v ~ U[−0.3, −0.15]), the
    rest v ~ U[−0.3, 1.5], all with ψ̇ ~ U[±1.5]."""
    env = LocoEnv(EnvConfig(num_envs=4, nthread=1, terrain=TERRAIN, seed=2))
    try:
        _check_mix(_command_mix(env, 1500))
        assert env.command.dtype == torch.float64
    finally:
        env.close()
    for bad in (
        {"still_fraction": -0.1},
        {"still_fraction": 0.6, "turn_fraction": 0.5},
        {"backward_fraction": -0.1},
        {"still_fraction": 0.5, "turn_fraction": 0.3, "backward_fraction": 0.3},
    ):
        with pytest.raises(ValueError, match="backward_fraction"):
            EnvConfig(**bad)


@pytest.mark.heavy
@needs_mujoco_warp
def test_warp_env_command_mix():
    """LocoEnv on MuJoCo Warp draws the same mix (warp:cpu)."""
    env = LocoEnv(EnvConfig(num_envs=64, device="warp:cpu", terrain=TERRAIN, seed=2))
    try:
        _check_mix(_command_mix(env, 100))
    finally:
        env.close()
