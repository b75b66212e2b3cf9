"""The π_loco environment (LocoEnv) on both simulators: CPU MuJoCo and MuJoCo Warp on Warp's CPU device.

The quick tests compare the torch and NumPy bodies of the rules (rewards, scans, heightmap lookups,
rotations, fall) on random inputs, and step LocoEnv on CpuSim. The ``heavy`` ones step MuJoCo Warp on
Warp's CPU device (first kernel compile ≈ 40 s per machine, cached in ~/.cache/warp afterwards).
"""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
import torch

from leap.go2 import rewards as R
from leap.go2 import scan
from leap.go2.env import EnvConfig, LocoEnv
from leap.go2.model import STAND_POSE, HeightField, height_at_torch
from leap.go2.rules import is_fall, quat_to_matrix
from leap.go2.terrain import TerrainConfig

TINY_TERRAIN = TerrainConfig(levels=1, patch=4.0, resolution=0.1)
FLAT_CENTRE = (2.0, 2.0, 0.3)
"""Spawn (x, y, yaw) at the centre of the tiny map's flat patch (column 0, row 0)."""
F32 = {"atol": 1e-5, "rtol": 1e-5}


needs_mujoco_warp = pytest.mark.skipif(
    importlib.util.find_spec("mujoco_warp") is None, reason="needs mujoco_warp (the mujoco-warp extra)"
)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float32 if np.asarray(x).dtype.kind == "f" else None)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.double().numpy() if x.is_floating_point() else x.numpy()


def test_reward_terms_torch_equal_numpy():
    """Every reward term gives the same values for torch float32 tensors as for NumPy float64 arrays."""
    rng = np.random.default_rng(0)
    n = 7
    cmd = np.c_[rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)]
    cmd[0] = 0.0  # a still command: stand_still on, gait terms off
    cmd[1] = [0.05, -0.05]
    first = rng.random((n, 4)) < 0.5
    contact = rng.random((n, 4)) < 0.5
    args = {
        "track_lin_vel": (rng.normal(size=(n, 2)), cmd),
        "track_ang_vel": (rng.normal(size=n), cmd),
        "lin_vel_z": (rng.normal(size=n),),
        "ang_vel_xy": (rng.normal(size=(n, 3)),),
        "torques": (rng.normal(size=(n, 12)) * 10,),
        "joint_acc": (rng.normal(size=(n, 12)), rng.normal(size=(n, 12)), 0.02),
        "action_rate": (rng.normal(size=(n, 12)), rng.normal(size=(n, 12))),
        "orientation": (rng.normal(size=(n, 3)),),
        "undesired_contacts": (rng.uniform(0, 3, (n, 4)),),
        "feet_air_time": (first, rng.uniform(0, 1.0, (n, 4)), cmd),  # past AIR_TIME_MAX too
        "foot_clearance": (rng.uniform(0, 0.2, (n, 4)), rng.uniform(0, 2, (n, 4))),
        "stride": (first, rng.uniform(-0.3, 0.5, (n, 4)), cmd),
        "trot": (contact, cmd),
        "stand_still": (rng.normal(size=(n, 12)), STAND_POSE, cmd),
    }
    assert set(args) | {"termination"} == set(R.RewardWeights().names())
    for name, a in args.items():
        fn = getattr(R, name)
        ref = fn(*a)
        got = fn(*(x if isinstance(x, float) else _t(x) for x in a))
        assert isinstance(got, torch.Tensor) and got.dtype == torch.float32 and got.shape == (n,), name
        assert ref.dtype == np.float64, name
        np.testing.assert_allclose(_np(got), ref, rtol=1e-5, atol=1e-4, err_msg=name)
    # the gates really act: trot needs motion and alternating front feet
    assert _np(
        R.trot(_t(np.array([[True, False, False, True]] * 2)), _t(np.array([[1.0, 0], [0, 0]])))
    ).tolist() == [
        1.0,
        0.0,
    ]


def test_height_at_and_scans_torch_equal_numpy():
    """height_at_torch, scan_points/actor_pattern/height_scan twins match NumPy (clamped borders, clipping)."""
    rng = np.random.default_rng(1)
    field = HeightField(
        heights=rng.uniform(-1.5, 1.5, (12, 9)).astype(np.float32), resolution=0.25, origin=(-1.0, 0.5)
    )
    # points at cell centres (no float32 border ambiguity) plus far outside (clamped to border cells)
    ix, iy = rng.integers(-3, 12, 50), rng.integers(-3, 15, 50)
    x = -1.0 + (ix + 0.5) * 0.25
    y = 0.5 + (iy + 0.5) * 0.25
    got = height_at_torch(_t(field.heights), 0.25, field.origin, _t(x), _t(y))
    np.testing.assert_array_equal(_np(got), field.height_at(x, y))
    cmd = np.array([[1.0, 0.0], [-0.5, 1.0], [0.0, -1.5], [0.1, 1e-9]])
    np.testing.assert_allclose(_np(scan.actor_pattern_torch(_t(cmd))), scan.actor_pattern(cmd), **F32)
    base = np.c_[rng.uniform(0, 1, (4, 2)), rng.uniform(0, 1, 4)]
    yaw = rng.uniform(-3, 3, 4)
    for pat in (scan.critic_pattern(), scan.actor_pattern(cmd)):
        np.testing.assert_allclose(
            _np(scan.scan_points_torch(_t(base[:, :2]), _t(yaw), _t(pat))),
            scan.scan_points(base[:, :2], yaw, pat),
            **F32,
        )
    # a smooth map: a float32 point that crosses a cell border changes the value by little
    xs = np.arange(9) * 0.25
    smooth = HeightField(
        heights=(0.01 * xs[None, :] + np.zeros((12, 1))).astype(np.float32),
        resolution=0.25,
        origin=(-1.0, 0.5),
    )
    ref = scan.height_scan(smooth, base, yaw, scan.critic_pattern(), nominal_height=0.3)
    got = scan.height_scan_torch(
        _t(smooth.heights),
        0.25,
        smooth.origin,
        _t(base),
        _t(yaw),
        _t(scan.critic_pattern()),
        nominal_height=0.3,
    )
    np.testing.assert_allclose(_np(got), ref, atol=0.011)
    with pytest.raises(ValueError, match="base_pos"):
        scan.height_scan_torch(
            _t(smooth.heights),
            0.25,
            smooth.origin,
            _t(base[:, :2]),
            _t(yaw),
            _t(scan.critic_pattern()),
            nominal_height=0.3,
        )


def test_rotation_and_fall_torch_equal_numpy():
    """quat_to_matrix / is_fall on tensors equal their NumPy results (tilt and contact-force branches)."""
    rng = np.random.default_rng(2)
    q = rng.normal(size=(6, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(_np(quat_to_matrix(_t(q))), quat_to_matrix(q), **F32)
    g = -quat_to_matrix(q)[:, 2, :]
    force = np.array([0.0, 10.0, 50.0, 0.0, 100.0, 0.0])
    weight = np.full(6, 150.0)
    assert _np(is_fall(_t(g), _t(force), _t(weight))).tolist() == is_fall(g, force, weight).tolist()


def test_cpu_env_is_float64_on_the_cpu_device():
    """On CpuSim the env's tensors are float64 CPU tensors and the observations float32; a step time-out
    reports the critic observation of the state it reached (before the reset) for the bootstrap."""
    env = LocoEnv(dataclasses.replace(_fixed_config(2, "cpu"), episode_s=0.06))
    assert env.dtype == torch.float64 and env.host_reads and env.device == torch.device("cpu")
    assert env.obs.dtype == torch.float32 and env.critic_obs.dtype == torch.float32
    assert env.command.dtype == torch.float64 and env.base_frame()["pos"].dtype == torch.float64
    for _ in range(2):
        _, cobs, reward, done, info = env.step(torch.zeros(2, 12))
        assert not done.any() and torch.equal(info["final_critic_obs"], cobs)
    _, cobs, reward, done, info = env.step(torch.zeros(2, 12))
    assert done.all() and info["time_out"].all() and not info["fall"].any()
    assert not torch.equal(info["final_critic_obs"], cobs)  # the respawned robots observe afresh
    b = info["base"]
    np.testing.assert_allclose(info["final_critic_obs"][:, :3], b["v_body"].float())
    assert reward.dtype == torch.float64 and (env.step_count == 0).all()
    env.close()


def _indexed_and_masked_writes(a, b, tensor) -> torch.Tensor:
    """The same random states and DR values for worlds 0 and 2: through set_state/set_params on ``a``,
    through set_state_where/set_params_where on ``b`` (arrays made tensors by ``tensor``); the mask."""
    rng = np.random.default_rng(4)
    q, v = rng.normal(size=(3, 19)), rng.normal(size=(3, 18))
    fr, mo, ms = rng.uniform(0.4, 1.2, 3), rng.uniform(-1, 2, 3), rng.uniform(0.9, 1.1, 3)
    idx = np.array([0, 2])
    a.set_state(idx, q[idx], v[idx])
    a.set_params(idx, friction=fr[idx], mass_offset=mo[idx], motor_strength=ms[idx])
    mask = torch.tensor([True, False, True])
    b.set_state_where(mask, tensor(q), tensor(v))
    b.set_params_where(mask, friction=tensor(fr), mass_offset=tensor(mo), motor_strength=tensor(ms))
    return mask


def test_cpu_masked_writes_equal_indexed_writes(flat_model):
    """CpuSim.set_state_where/set_params_where write exactly what set_state/set_params write."""
    from leap.go2.sim import CpuSim

    a, b = CpuSim(flat_model, 3, nthread=0), CpuSim(flat_model, 3, nthread=0)
    _indexed_and_masked_writes(a, b, torch.from_numpy)
    assert np.array_equal(a.state, b.state)
    for ma, mb in zip(a.models, b.models, strict=True):
        for k in (
            "geom_friction",
            "body_mass",
            "actuator_gainprm",
            "actuator_biasprm",
            "actuator_forcerange",
        ):
            assert np.array_equal(getattr(ma, k), getattr(mb, k)), k
    assert torch.equal(b.torch["qpos"], torch.from_numpy(b.qpos))
    ctrl = torch.as_tensor(np.tile(STAND_POSE, (3, 1)))
    sd = b.step_torch(ctrl, 4)
    assert sd.shape == (4, 3, 45) and sd.dtype == torch.float64
    np.testing.assert_array_equal(sd.transpose(0, 1).numpy(), a.step(np.tile(STAND_POSE, (3, 1)), 4))
    b.check_overflow()  # nothing to check on CPU MuJoCo


def _fixed_config(n: int, device: str = "warp:cpu") -> EnvConfig:
    """A config with every randomisation range collapsed to one value."""
    return EnvConfig(
        num_envs=n,
        device=device,
        nthread=0,
        terrain=TINY_TERRAIN,
        friction_range=(0.8, 0.8),
        mass_offset_range=(0.5, 0.5),
        motor_strength_range=(1.05, 1.05),
        command_resample_s=0.1,  # resampling (of a fixed command) every 5 steps
    )


def _flip(env, i: int) -> None:
    """Turn robot ``i`` upside down through the NumPy simulator interface (both envs use it)."""
    q = env.sim.qpos.copy()
    q[i, 3:7] = [0.0, 1.0, 0.0, 0.0]
    env.sim.set_state(np.array([i]), q[i : i + 1], np.zeros((1, 18)))


@pytest.mark.heavy
@needs_mujoco_warp
def test_warp_env_equals_cpu_env_step_for_step():
    """LocoEnv on MuJoCo Warp (float32) gives the same obs, critic obs, rewards, dones and falls as on
    CPU MuJoCo (float64) over 7 steps with a forced fall and reset.

    The two are different solvers, not one solver in two precisions: from identical states a control
    step's joint velocities differ by up to 0.4 rad/s once feet make and break contact under these
    random actions (warp:cpu, mujoco_warp 4.0.0 against MuJoCo 4.0.0, from step 8 on; 2026-12-20), so the
    comparison spans the steps before that, which hold the fall and the reset."""
    n = 3
    ref = LocoEnv(_fixed_config(n, "cpu"), fixed_command=(0.6, 0.3), spawn=FLAT_CENTRE)
    env = LocoEnv(_fixed_config(n), fixed_command=(0.6, 0.3), spawn=FLAT_CENTRE)
    np.testing.assert_allclose(_np(env.obs), ref.obs, atol=1e-4)
    np.testing.assert_allclose(_np(env.critic_obs), ref.critic_obs, atol=1e-4)
    rng = np.random.default_rng(3)
    falls = []
    for t in range(7):
        if t == 4:
            _flip(ref, 1)
            _flip(env, 1)
        a = rng.normal(0, 0.5, (n, 12))
        o1, c1, r1, d1, i1 = (_np(x) if isinstance(x, torch.Tensor) else x for x in ref.step(_t(a)))
        i1 = {k: _np(v) if isinstance(v, torch.Tensor) else v for k, v in i1.items()}
        i1["terms"] = {k: _np(v) for k, v in i1["terms"].items()}
        o2, c2, r2, d2, i2 = env.step(_t(a))
        assert o2.shape == (n, 66) and c2.shape == (n, 190) and o2.dtype == torch.float32
        np.testing.assert_array_equal(_np(d2), d1, err_msg=f"step {t}")
        np.testing.assert_array_equal(_np(i2["fall"]), i1["fall"])
        np.testing.assert_array_equal(_np(i2["time_out"]), i1["time_out"])
        np.testing.assert_array_equal(_np(i2["contact"]), i1["contact"])
        np.testing.assert_allclose(_np(o2), o1, atol=5e-4, rtol=0, err_msg=f"step {t}")
        np.testing.assert_allclose(_np(c2), c1, atol=5e-4, rtol=0, err_msg=f"step {t}")
        np.testing.assert_allclose(_np(r2), r1, atol=1e-5, rtol=0, err_msg=f"step {t}")
        for k, v in i1["terms"].items():
            np.testing.assert_allclose(_np(i2["terms"][k]), v, atol=1e-3, rtol=1e-3, err_msg=f"{k} step {t}")
        np.testing.assert_array_equal(_np(env.step_count), _np(ref.step_count))
        np.testing.assert_allclose(_np(env.command_odom), _np(ref.command_odom), atol=1e-5)
        falls.append(i1["fall"].copy())
    assert np.array(falls)[:, 1].any() and not np.array(falls)[:, [0, 2]].any()  # the flip was a fall
    stats = env.pop_episode_stats()
    assert stats["length_s"] == pytest.approx(5 * env.dt) and stats["termination"] == pytest.approx(-5.0)
    assert env.pop_episode_stats() == {}
    env.sim.check_overflow()
    ref.close()
    env.close()


@pytest.mark.heavy
@needs_mujoco_warp
def test_reset_writes_only_the_reset_worlds():
    """reset_envs(mask) changes the masked worlds' sim state, DR rows and env state; the others stay bit-identical."""
    env = LocoEnv(EnvConfig(num_envs=4, device="warp:cpu", terrain=TINY_TERRAIN, seed=5))
    with pytest.raises(ValueError, match="action"):
        env.step(torch.zeros(4, 11))
    for _ in range(3):
        env.step(torch.zeros(4, 12))
    sim_before = {k: v.clone() for k, v in env.sim.torch.items()}
    dr_before = {k: v.clone() for k, v in env.sim._params.items()}
    names = (
        "level",
        "kind",
        "command",
        "step_count",
        "air_time",
        "contact",
        "liftoff_xy",
        "params",
        "spawn_xy",
        "command_odom",
    )
    env_before = {k: getattr(env, k).clone() for k in names}
    mask = torch.tensor([False, True, False, True])
    env.reset_envs(mask)
    keep = ~mask
    for k in ("qpos", "qvel", "time", "qacc_warmstart"):
        assert torch.equal(env.sim.torch[k][keep], sim_before[k][keep]), k
    assert (env.sim.torch["time"][mask] == 0).all() and (env.sim.torch["qvel"][mask] == 0).all()
    assert not torch.equal(env.sim.torch["qpos"][mask], sim_before["qpos"][mask])
    for k, v in dr_before.items():
        assert torch.equal(env.sim._params[k][keep], v[keep]), k
    assert not torch.equal(env.sim._params["body_mass"][mask], dr_before["body_mass"][mask])
    for k, v in env_before.items():
        assert torch.equal(getattr(env, k)[keep], v[keep]), k
    assert (env.step_count[mask] == 0).all() and not torch.equal(env.params[mask], env_before["params"][mask])
    # spawns follow the rule: patch centre of (level, kind) + U[±0.2 m]² (exactly the centre on planks)
    centre = env.loco_terrain.patch_centre(_np(env.level), _np(env.kind))
    off = np.abs(_np(env.spawn_xy) - centre)
    planks = _np(env.kind) == 2
    assert (off <= 0.2 + 1e-6).all() and (off[planks] < 1e-6).all()
    np.testing.assert_allclose(_np(env.sim.torch["qpos"][mask, :2]), _np(env.spawn_xy[mask]), atol=1e-6)
    env.close()


@pytest.mark.heavy
@needs_mujoco_warp
def test_overflow_is_accumulated_and_raised_by_check():
    """step_torch never raises on a buffer overflow; check_overflow raises it once (naming njmax) and clears it."""
    from leap.go2.model import build_model
    from leap.go2.sim import WarpSim

    sim = WarpSim(build_model(), 2, device="cpu", njmax=8)
    ctrl = torch.as_tensor(np.tile(STAND_POSE, (2, 1)), dtype=torch.float32)
    for _ in range(5):
        sd = sim.step_torch(ctrl, 4)
    assert sd.shape == (4, 2, 45)
    with pytest.raises(RuntimeError, match="njmax"):
        sim.check_overflow()
    sim.check_overflow()  # cleared


@pytest.mark.heavy
@needs_mujoco_warp
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (sync debug mode)")
def test_step_has_no_host_sync_on_cuda():
    """Under torch.cuda.set_sync_debug_mode('error'), LocoEnv.step on Warp runs (no synchronising torch op)."""
    env = LocoEnv(EnvConfig(num_envs=4, device="warp:cuda:0", terrain=TINY_TERRAIN))
    a = torch.zeros(4, 12, device=env.device)
    env.step(a)  # first call: graph capture outside the check
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(3):
            env.step(a)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    env.close()


@pytest.mark.heavy
@needs_mujoco_warp
def test_train_one_iteration_on_warp(tmp_path):
    """train() on warp:cpu: one iteration, the usual log keys; resume restores levels and RNG."""
    from leap.go2.train import preset, train
    from leap.learn.checkpoint import load_checkpoint

    cfg = preset("smoke", out=str(tmp_path / "run"))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, device="warp:cpu", terrain=TINY_TERRAIN))
    rec = train(cfg)
    keys = {
        "iteration",
        "total_steps",
        "mean_step_reward",
        "track_err_v",
        "track_err_yaw_rate",
        "falls_per_step",
    }
    assert keys <= set(rec) and rec["iteration"] == 1 and rec["total_steps"] == 4 * 8
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ckpt["env_rng"] is not None and len(ckpt["levels"]) == 4
    rec2 = train(dataclasses.replace(cfg, iterations=2))
    assert rec2["iteration"] == 2


@pytest.mark.heavy
@needs_mujoco_warp
def test_step_reads_nothing_back_to_the_host(monkeypatch):
    """LocoEnv.step on Warp (with resets and resampling) calls no host-reading tensor method and no
    boolean-mask indexing: the CPU stand-in for CUDA's sync check (they raise here while step runs)."""
    env = LocoEnv(dataclasses.replace(_fixed_config(2), command_resample_s=0.02, episode_s=0.06))
    env.step(torch.zeros(2, 12))  # first call records the physics graph

    def forbidden(name):
        def f(*args, **kwargs):
            raise AssertionError(f"host synchronisation in step: Tensor.{name}")

        return f

    for name in (
        "item",
        "tolist",
        "numpy",
        "cpu",
        "nonzero",
        "__bool__",
        "__float__",
        "__int__",
        "masked_select",
    ):
        monkeypatch.setattr(torch.Tensor, name, forbidden(name))
    monkeypatch.setattr(torch, "nonzero", forbidden("torch.nonzero"))
    get, put = torch.Tensor.__getitem__, torch.Tensor.__setitem__

    def no_mask(idx):
        items = idx if isinstance(idx, tuple) else (idx,)
        if any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items):
            raise AssertionError("host synchronisation in step: boolean-mask indexing")

    monkeypatch.setattr(torch.Tensor, "__getitem__", lambda self, idx: (no_mask(idx), get(self, idx))[1])
    monkeypatch.setattr(
        torch.Tensor, "__setitem__", lambda self, idx, v: (no_mask(idx), put(self, idx, v))[1]
    )
    dones = []
    for _ in range(4):  # 3 steps = one episode: a time-out and reset inside the guarded steps
        dones.append(env.step(torch.zeros(2, 12))[3].clone())
    monkeypatch.undo()
    assert torch.stack(dones).any()  # the reset path ran under the guard
    with pytest.raises(AssertionError, match="item"):  # the guard itself works
        monkeypatch.setattr(torch.Tensor, "item", forbidden("item"))
        torch.zeros(()).item()
    monkeypatch.undo()
    env.close()


@needs_mujoco_warp
def test_masked_writes_equal_indexed_writes(flat_model):
    """WarpSim.set_state_where/set_params_where write exactly what set_state/set_params write (no step kernels)."""
    from leap.go2.sim import WarpSim

    a, b = WarpSim(flat_model, 3, device="cpu"), WarpSim(flat_model, 3, device="cpu")
    for sim in (a, b):  # distinct non-zero starting states
        sim.torch["qvel"].fill_(0.5)
        sim.torch["time"].fill_(1.0)
        sim.torch["qacc_warmstart"].fill_(2.0)
    mask = _indexed_and_masked_writes(a, b, _t)
    for k in ("qpos", "qvel", "time", "act", "qacc_warmstart"):
        assert torch.equal(a.torch[k], b.torch[k]), k
    for k in a._params:
        assert torch.equal(a._params[k], b._params[k]), k
    assert b.torch["time"].tolist() == [0.0, 1.0, 0.0]
    q, v = np.zeros((3, 19)), np.zeros((3, 18))
    with pytest.raises(ValueError, match="mask"):
        b.set_state_where(torch.tensor([1, 0, 1]), _t(q), _t(v))
    with pytest.raises(ValueError, match="qpos"):
        b.set_state_where(mask, _t(q[:2]), _t(v))
    with pytest.raises(ValueError, match="ctrl"):
        b.step_torch(torch.zeros(3, 11), 4)
