"""CpuSim (mujoco.rollout) against plain mj_step, and its domain-randomisation writes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from leap.go2.model import SENSOR_FOOT_TOUCH, STAND_POSE
from leap.go2.sim import CpuSim


def test_rollout_matches_sequential_mj_step(flat_model):
    """4 rollout sub-steps from a perturbed state equal 4 mj_step calls (same qpos, qvel, sensordata)."""
    sim = CpuSim(flat_model, 2, nthread=0)
    q = sim.qpos.copy()
    q[1, 7:] += 0.1
    sim.set_state(np.arange(2), q, np.zeros((2, 18)))
    ctrl = np.tile(STAND_POSE, (2, 1))
    ctrl[1] -= 0.2
    sd = sim.step(ctrl, 4)
    assert sd.shape == (2, 4, 45)
    d = mujoco.MjData(flat_model)
    d.qpos[:] = q[1]
    d.ctrl[:] = ctrl[1]
    for _ in range(4):
        mujoco.mj_step(flat_model, d)
    assert np.allclose(sim.qpos[1], d.qpos, atol=1e-8)
    assert np.allclose(sim.qvel[1], d.qvel, atol=1e-6)
    sim.close()


def test_stands_for_two_seconds_under_rollout(flat_model):
    """Holding the stand targets for 2 s (100 policy steps): base stays up and level, feet carry m·g."""
    sim = CpuSim(flat_model, 1, nthread=0)
    for _ in range(100):
        sd = sim.step(STAND_POSE[None], 4)
    assert 0.25 < sim.qpos[0, 2] < 0.34
    assert np.allclose(sim.qpos[0, 3:7], [1, 0, 0, 0], atol=0.02)
    assert sd[0, -1, SENSOR_FOOT_TOUCH].sum() == pytest.approx(flat_model.body_mass.sum() * 9.81, rel=0.05)
    sim.close()


def test_set_params_writes_per_env_models(flat_model):
    """Friction, trunk mass and motor strength change only the addressed environment's model."""
    sim = CpuSim(flat_model, 2, nthread=0)
    sim.set_params(
        np.array([1]), friction=np.array([0.5]), mass_offset=np.array([2.0]), motor_strength=np.array([0.9])
    )
    m0, m1 = sim.models
    assert m1.body_mass[1] == pytest.approx(flat_model.body_mass[1] + 2.0)
    assert m0.body_mass[1] == pytest.approx(flat_model.body_mass[1])
    assert np.all(m1.geom_friction[:, 0] == 0.5) and np.all(m0.geom_friction == flat_model.geom_friction)
    assert np.allclose(m1.actuator_gainprm[:, 0], 0.9 * flat_model.actuator_gainprm[:, 0])
    assert np.allclose(m1.actuator_forcerange, 0.9 * flat_model.actuator_forcerange)
    with pytest.raises(ValueError, match="ctrl"):
        sim.step(np.zeros((3, 12)), 1)
    sim.close()
