"""WarpSim (MuJoCo Warp) on Warp's CPU device against CPU MuJoCo: dynamics, per-world DR, resets, env, CLI.

The stepping tests are ``heavy``: the first ``mujoco_warp.step`` of a process compiles the Warp kernels
(≈ 30–60 s cold on the 2-core box; later processes load them from Warp's kernel cache in seconds).
The non-heavy tests build a WarpSim (``put_model``/``put_data``, no step kernels) and check the writes.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp")
wp = pytest.importorskip("warp")

from leap.go2.env import EnvConfig, LocoEnv  # noqa: E402
from leap.go2.model import SENSOR_FOOT_POS, SENSOR_FOOT_TOUCH, STAND_POSE, HeightField, build_model  # noqa: E402
from leap.go2.sim import WARP_DR_FIELDS, CpuSim, WarpSim  # noqa: E402
from leap.go2.terrain import TerrainConfig  # noqa: E402

# float32 Warp vs float64 MuJoCo C over 3 policy steps (12 physics steps), measured ≤ 1e-6 m / 1e-5
# (rad/s, m/s) / 4e-4 N on the plane: the tolerances leave a 100× margin.
QPOS_TOL, QVEL_TOL, SENSOR_ATOL, SENSOR_RTOL = 1e-4, 1e-3, 5e-2, 1e-3
HFIELD_QPOS_TOL, HFIELD_FORCE_TOL = 2e-2, 30.0  # measured 6.6e-3 m/rad, 14 N (207 N with 1 mm margins)
POLICY_STEPS, DECIM = 3, 4


def _controls(n: int, seed: int = 0) -> list[np.ndarray]:
    """POLICY_STEPS joint-target arrays (n, 12): the stand pose plus N(0, 0.3 rad) noise."""
    rng = np.random.default_rng(seed)
    return [np.tile(STAND_POSE, (n, 1)) + 0.3 * rng.standard_normal((n, 12)) for _ in range(POLICY_STEPS)]


def _initial_state(model, n: int, *, x: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Stand keyframe at base x = ``x`` [m], env i's joints offset by 0.05·i rad (distinct worlds)."""
    q = np.tile(model.key_qpos[0], (n, 1))
    q[:, 0] = x
    q[:, 7:] += 0.05 * np.arange(n)[:, None]
    return q, np.zeros((n, model.nv))


def _run(sim, q, v, controls) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Set the state, apply the controls; returns qpos (n, 19), qvel (n, 18), sensordata (n, steps·4, 45)."""
    sim.set_state(np.arange(len(q)), q, v)
    sd = np.concatenate([sim.step(c, DECIM) for c in controls], axis=1)
    return sim.qpos.copy(), sim.qvel.copy(), sd


def _assert_close(a, b) -> None:
    qa, va, sa = a
    qb, vb, sb = b
    np.testing.assert_allclose(qa, qb, atol=QPOS_TOL, rtol=0)
    np.testing.assert_allclose(va, vb, atol=QVEL_TOL, rtol=0)
    np.testing.assert_allclose(sa, sb, atol=SENSOR_ATOL, rtol=SENSOR_RTOL)


def _zero_margin(model):
    """A copy of ``model`` with every geom margin 0 (mujoco_warp 4.0.0's hfield margin differs: docs/go2.md)."""
    m = copy.copy(model)
    m.geom_margin[:] = 0.0
    return m


@pytest.fixture(scope="module")
def step_hfield_model():
    """The Go2 on a 2 × 2 m hfield (r = 0.05 m) with a 5 cm step up at x = 0."""
    h = np.zeros((40, 40))
    h[:, 20:] = 0.05
    return build_model(HeightField(heights=h, resolution=0.05, origin=(-1.0, -1.0)))


def test_set_state_and_set_params_touch_only_the_addressed_worlds(flat_model):
    """set_state/set_params on world 1 of 3 write its rows only (state, time, warm start; DR model rows)."""
    sim = WarpSim(flat_model, 3, device="cpu")
    assert sim.device.is_cpu and sim.qpos.shape == (3, 19) and sim.qvel.shape == (3, 18)
    for k in WARP_DR_FIELDS:  # one model row per world: the supported batch_sizes of put_model
        assert getattr(sim.m, k).shape[0] == 3, k
    sim.torch["qacc_warmstart"][:] = 7.0
    sim.torch["time"][:] = 1.5
    q0, v0 = sim.qpos.copy(), sim.qvel.copy()
    q = q0[1:2].copy()
    q[0, :3] = [0.4, -0.2, 0.5]
    v = np.full((1, 18), 0.25)
    sim.set_state(np.array([1]), q, v)
    np.testing.assert_allclose(sim.qpos[1], q[0], atol=1e-7)
    np.testing.assert_allclose(sim.qvel[1], v[0], atol=1e-7)
    np.testing.assert_array_equal(sim.qpos[[0, 2]], q0[[0, 2]])
    np.testing.assert_array_equal(sim.qvel[[0, 2]], v0[[0, 2]])
    assert sim.torch["time"].tolist() == [1.5, 0.0, 1.5]
    assert sim.torch["qacc_warmstart"][:, 0].tolist() == [7.0, 0.0, 7.0]

    sim.set_params(
        np.array([1]), friction=np.array([0.5]), mass_offset=np.array([2.0]), motor_strength=np.array([0.9])
    )
    mass = sim.m.body_mass.numpy()
    assert mass[1, 1] == pytest.approx(flat_model.body_mass[1] + 2.0, abs=1e-5)
    np.testing.assert_allclose(mass[[0, 2]], np.tile(flat_model.body_mass, (2, 1)), atol=1e-6)
    fr = sim.m.geom_friction.numpy()
    assert np.all(fr[1, :, 0] == 0.5)
    np.testing.assert_allclose(fr[[0, 2]], np.tile(flat_model.geom_friction, (2, 1, 1)), atol=1e-7)
    gain, bias = sim.m.actuator_gainprm.numpy(), sim.m.actuator_biasprm.numpy()
    np.testing.assert_allclose(gain[1, :, 0], 0.9 * flat_model.actuator_gainprm[:, 0], rtol=1e-6)
    np.testing.assert_allclose(bias[1, :, 1:3], 0.9 * flat_model.actuator_biasprm[:, 1:3], rtol=1e-6)
    np.testing.assert_allclose(gain[0, :, 0], flat_model.actuator_gainprm[:, 0], rtol=1e-6)
    frc = sim.m.actuator_forcerange.numpy()
    np.testing.assert_allclose(frc[1], 0.9 * flat_model.actuator_forcerange, rtol=1e-6)
    np.testing.assert_allclose(frc[2], flat_model.actuator_forcerange, rtol=1e-6)


def test_bad_inputs_are_rejected(flat_model):
    """Wrong shapes, out-of-range indices, non-finite values and unknown devices raise ValueError."""
    sim = WarpSim(flat_model, 2, device="cpu")
    with pytest.raises(ValueError, match="ctrl"):
        sim.step(np.zeros((3, 12)), 1)
    with pytest.raises(ValueError, match="nstep"):
        sim.step(np.zeros((2, 12)), 0)
    with pytest.raises(ValueError, match="qpos"):
        sim.set_state(np.array([0]), np.zeros((1, 18)), np.zeros((1, 18)))
    with pytest.raises(ValueError, match="index"):
        sim.set_state(np.array([2]), np.zeros((1, 19)), np.zeros((1, 18)))
    with pytest.raises(ValueError, match="friction"):
        sim.set_params(
            np.array([0]), friction=np.array([np.nan]), mass_offset=np.zeros(1), motor_strength=np.ones(1)
        )
    with pytest.raises(ValueError, match="num_envs"):
        WarpSim(flat_model, 0, device="cpu")
    with pytest.raises(ValueError, match="device"):
        WarpSim(flat_model, 1, device="tpu:7")
    with pytest.raises(ValueError, match="device"):
        EnvConfig(device="warp:")
    assert (
        EnvConfig(device="warp:cuda:0").warp_device == "cuda:0"
        and EnvConfig(device="warp").warp_device is None
    )


@pytest.mark.heavy
def test_matches_mj_step_on_plane(flat_model):
    """2 worlds × 3 policy steps on the plane: WarpSim (Warp CPU, float32) = sequential mj_step within tolerance."""
    q, v = _initial_state(flat_model, 2)
    controls = _controls(2)
    warp = _run(WarpSim(flat_model, 2, device="cpu"), q, v, controls)
    ref = _run(CpuSim(flat_model, 2, nthread=0), q, v, controls)
    # CpuSim itself = plain mj_step (tested in test_sim.py): spot-check world 1.
    d = mujoco.MjData(flat_model)
    d.qpos[:] = q[1]
    for c in controls:
        d.ctrl[:] = c[1]
        for _ in range(DECIM):
            mujoco.mj_step(flat_model, d)
    np.testing.assert_allclose(ref[0][1], d.qpos, atol=1e-8)
    _assert_close(warp, ref)
    assert np.abs(warp[0] - q).max() > 100 * QPOS_TOL  # the robot did move


@pytest.mark.heavy
def test_matches_mj_step_on_hfield(step_hfield_model):
    """2 worlds on a small hfield (below / on top of a 5 cm step), 3 policy steps: WarpSim ≈ mj_step (margins 0).

    Looser than on the plane: mujoco_warp keeps ≤ 4 contacts per hfield–geom pair where MuJoCo C keeps
    every touching prism's, so the contact sets differ when a foot spans several triangles (docs/go2.md).
    """
    model = _zero_margin(step_hfield_model)
    q, v = _initial_state(model, 2)
    q[:, 0] = [-0.25, 0.6]  # all feet on the low side / on the 5 cm top
    q[1, 2] += 0.05
    v = np.zeros_like(v)
    controls = _controls(2, seed=1)
    warp = _run(WarpSim(model, 2, device="cpu"), q, v, controls)
    ref = _run(CpuSim(model, 2, nthread=0), q, v, controls)
    np.testing.assert_allclose(warp[0], ref[0], atol=HFIELD_QPOS_TOL, rtol=0)
    np.testing.assert_allclose(
        warp[2][:, :, SENSOR_FOOT_TOUCH], ref[2][:, :, SENSOR_FOOT_TOUCH], atol=HFIELD_FORCE_TOL
    )
    np.testing.assert_allclose(
        warp[2][:, :, SENSOR_FOOT_POS], ref[2][:, :, SENSOR_FOOT_POS], atol=HFIELD_QPOS_TOL
    )
    assert np.abs(warp[0] - q).max() > 5 * HFIELD_QPOS_TOL  # the robot did move
    assert (ref[2][:, :, :4] > 1.0).any(axis=(1, 2)).all() and (warp[2][:, :, :4] > 1.0).any(
        axis=(1, 2)
    ).all()


@pytest.mark.heavy
def test_graph_replay_equals_eager_launches(flat_model):
    """The captured-graph step (default) gives bit-identical states and sensordata to eager kernel launches."""
    q, v = _initial_state(flat_model, 2)
    controls = _controls(2, seed=4)
    graph = WarpSim(flat_model, 2, device="cpu")
    eager = WarpSim(flat_model, 2, device="cpu", graph=False)
    a, b = _run(graph, q, v, controls), _run(eager, q, v, controls)
    assert graph._graphs[DECIM] is not None and not eager._graphs  # the graph path was really taken
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    sd = graph.step(controls[0], 1)  # a second nstep gets its own graph
    assert sd.shape == (2, 1, 45) and set(graph._graphs) == {1, DECIM}


@pytest.mark.heavy
def test_domain_randomisation_reaches_only_its_world(flat_model):
    """A heavier trunk in world 1 and weaker, slipperier world 2 change only those worlds, exactly as on CPU."""
    n = 3
    q = np.tile(flat_model.key_qpos[0], (n, 1))
    v = np.zeros((n, flat_model.nv))
    controls = [np.tile(c[0], (n, 1)) for c in _controls(1, seed=2)]  # the same controls for every world
    sims = WarpSim(flat_model, n, device="cpu"), CpuSim(flat_model, n, nthread=0)
    for sim in sims:
        sim.set_params(
            np.array([1]), friction=np.array([0.6]), mass_offset=np.array([2.0]), motor_strength=np.ones(1)
        )
        sim.set_params(
            np.array([2]),
            friction=np.array([0.4]),
            mass_offset=np.array([0.0]),
            motor_strength=np.array([0.9]),
        )
    warp, ref = (_run(sim, q, v, controls) for sim in sims)
    _assert_close(warp, ref)  # each world got its own parameters, with CpuSim's meaning
    wq = warp[0]
    assert np.abs(wq[1] - wq[0]).max() > 100 * QPOS_TOL and np.abs(wq[2] - wq[0]).max() > 100 * QPOS_TOL
    nominal = _run(WarpSim(flat_model, 1, device="cpu"), q[:1], v[:1], [c[:1] for c in controls])
    np.testing.assert_allclose(wq[0], nominal[0][0], atol=1e-6)  # world 0 is the nominal robot


@pytest.mark.heavy
def test_set_state_mid_run_resets_only_that_world(flat_model):
    """After stepping, resetting world 0 leaves world 1 on the trajectory of an un-reset twin."""
    q, v = _initial_state(flat_model, 2)
    controls = _controls(2, seed=3)
    a, b = WarpSim(flat_model, 2, device="cpu"), WarpSim(flat_model, 2, device="cpu")
    for sim in (a, b):
        sim.set_state(np.arange(2), q, v)
        sim.step(controls[0], DECIM)
    a.set_state(np.array([0]), q[:1], v[:1])
    sd_a, sd_b = a.step(controls[1], DECIM), b.step(controls[1], DECIM)
    np.testing.assert_array_equal(a.qpos[1], b.qpos[1])
    np.testing.assert_array_equal(sd_a[1], sd_b[1])
    fresh = WarpSim(flat_model, 2, device="cpu")
    fresh.set_state(np.arange(2), q, v)
    fresh.step(controls[1], DECIM)
    np.testing.assert_allclose(a.qpos[0], fresh.qpos[0], atol=1e-6)  # world 0 restarted from q


@pytest.mark.heavy
def test_constraint_overflow_raises(flat_model):
    """A world needing more constraint rows than njmax (standing: 4 feet × 4 rows) raises, naming njmax."""
    sim = WarpSim(flat_model, 2, device="cpu", njmax=8)
    with pytest.raises(RuntimeError, match="njmax"):
        for _ in range(5):
            sim.step(np.tile(STAND_POSE, (2, 1)), DECIM)


@pytest.mark.heavy
def test_loco_env_runs_on_warp_cpu():
    """LocoEnv(device='warp:cpu') steps: shapes, finite values; a flipped robot is a fall and is reset."""
    cfg = EnvConfig(num_envs=2, device="warp:cpu", terrain=TerrainConfig(levels=1, patch=4.0, resolution=0.1))
    import warnings

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        env = LocoEnv(cfg)
    assert not [w for w in seen if "margin" in str(w.message)]  # the shipped go2.xml has margin 0
    assert isinstance(env.sim, WarpSim)
    obs, cobs, reward, done, info = env.step(torch.zeros(2, 12))
    assert obs.shape == (2, 66) and cobs.shape == (2, 190) and torch.isfinite(reward).all() and not done.any()
    q = env.sim.qpos.copy()
    q[1, 3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    env.sim.set_state(np.array([1]), q[1:], np.zeros((1, 18)))
    obs, cobs, reward, done, info = env.step(torch.zeros(2, 12))
    assert info["fall"].tolist() == [False, True] and done[1] and env.step_count[1] == 0
    assert torch.isfinite(obs).all() and torch.isfinite(cobs).all()
    env.close()


def test_train_cli_selects_the_simulator(capsys):
    """train-loco offers --sim; the gpu preset means MuJoCo Warp on CUDA."""
    from leap.go2.cli import main
    from leap.go2.train import preset

    assert preset("gpu").env.device == "warp:cuda:0" and preset("cpu").env.device == "cpu"
    with pytest.raises(SystemExit):
        main(["train-loco", "--help"])
    assert "--sim" in capsys.readouterr().out


@pytest.mark.heavy
@pytest.mark.filterwarnings("ignore:WarpSim:UserWarning")
def test_train_one_iteration_on_warp_cpu(tmp_path, capsys):
    """`train-loco --preset smoke --sim warp:cpu` runs one PPO iteration on WarpSim and writes its policy."""
    from leap.go2.cli import main

    main(["train-loco", "--preset", "smoke", "--sim", "warp:cpu", "--out", str(tmp_path / "run")])
    assert (tmp_path / "run" / "policy.pt").exists()
    assert '"iteration": 1' in capsys.readouterr().out
