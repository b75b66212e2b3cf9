"""The packaged Go2 MJCF against the published figures (Menagerie/URDF, Unitree, IsaacLab)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from leap.go2 import model as M


def _data_at(m, q_joints, quat=(1.0, 0.0, 0.0, 0.0), pos=(0.0, 0.0, 0.5)):
    d = mujoco.MjData(m)
    d.qpos[:3], d.qpos[3:7], d.qpos[7:] = pos, quat, q_joints
    mujoco.mj_kinematics(m, d)
    return d


def test_total_mass_matches_published(flat_model):
    """Total mass = 6.921 + 4·(0.678 + 1.152 + 0.241352) kg (Menagerie/URDF), ≈ 15 kg (Unitree)."""
    total = float(flat_model.body_mass.sum())
    assert total == pytest.approx(6.921 + 4 * (0.678 + 1.152 + 0.241352), abs=1e-9)
    assert total == pytest.approx(M.PUBLISHED_TOTAL_MASS, abs=1e-6)
    assert flat_model.body("base").mass[0] == pytest.approx(6.921)


def test_joint_axes_limits_and_motors(flat_model):
    """Hip axes x, thigh/calf axes y; published ranges; torque limits 23.7/45.43 N·m; kp 25, kd 0.5."""
    m = flat_model
    for leg in M.LEGS:
        assert np.allclose(m.joint(f"{leg}_hip_joint").axis, [1, 0, 0])
        assert np.allclose(m.joint(f"{leg}_thigh_joint").axis, [0, 1, 0])
        assert np.allclose(m.joint(f"{leg}_calf_joint").axis, [0, 1, 0])
        assert np.allclose(m.joint(f"{leg}_hip_joint").range, [-1.0472, 1.0472])
        assert np.allclose(m.joint(f"{leg}_calf_joint").range, [-2.7227, -0.83776])
    assert np.allclose(m.joint("FL_thigh_joint").range, [-1.5708, 3.4907])
    assert np.allclose(m.joint("RR_thigh_joint").range, [-0.5236, 4.5379])
    assert [m.actuator(i).name for i in range(m.nu)] == [n.removesuffix("_joint") for n in M.JOINT_NAMES]
    assert np.allclose(m.actuator_forcerange[:, 1], M.TORQUE_LIMITS)
    assert np.allclose(m.actuator_gainprm[:, 0], M.KP)
    assert np.allclose(m.actuator_biasprm[:, 1:3], [[-M.KP, -M.KD]] * 12)
    assert m.opt.timestep == M.PHYSICS_DT


def test_leg_kinematics_match_link_lengths(flat_model):
    """Foot = hip + (0, ±0.0955, 0) + R_y(θ)(0,0,−0.213) + R_y(θ+φ)(−0.002, 0, −0.213), by hand."""
    q_thigh, q_calf = 0.7, -1.3
    d = _data_at(flat_model, np.tile([0.0, q_thigh, q_calf], 4))
    for leg in M.LEGS:
        sx = 1 if leg[0] == "F" else -1
        sy = 1 if leg[1] == "L" else -1
        hip = np.array([sx * M.HIP_OFFSET[0], sy * M.HIP_OFFSET[1], 0.0])
        thigh = hip + np.array([0.0, sy * M.THIGH_OFFSET_Y, 0.0])
        # R_y(a) applied to (x, 0, z): (x cos a + z sin a, 0, −x sin a + z cos a)
        a = q_thigh
        knee = thigh + np.array([-M.THIGH_LENGTH * math.sin(a), 0.0, -M.THIGH_LENGTH * math.cos(a)])
        b = q_thigh + q_calf
        x, z = M.FOOT_OFFSET_X, -M.CALF_LENGTH
        foot = knee + np.array([x * math.cos(b) + z * math.sin(b), 0.0, -x * math.sin(b) + z * math.cos(b)])
        assert np.allclose(d.site(f"{leg}_foot").xpos, foot + np.array([0, 0, 0.5]), atol=1e-9), leg


def test_abduction_swings_leg_sideways(flat_model):
    """A positive hip angle about +x swings a foot below the axis to +y and up: R_x(θ)(0,y,z) = (0, y cosθ − z sinθ, …)."""
    q = np.tile([0.0, 0.0, -0.83776], 4)
    q[0] = 0.3  # FL hip
    d0 = _data_at(flat_model, np.tile([0.0, 0.0, -0.83776], 4))
    d1 = _data_at(flat_model, q)
    assert d1.site("FL_foot").xpos[1] > d0.site("FL_foot").xpos[1]
    assert d1.site("FL_foot").xpos[2] > d0.site("FL_foot").xpos[2]
    assert np.allclose(d1.site("FR_foot").xpos, d0.site("FR_foot").xpos)


def test_stand_keyframe_and_pd_standing(flat_model):
    """From the 'stand' keyframe the PD servos hold the robot up for 2 s: base high, level, feet down."""
    m = flat_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    assert np.allclose(d.qpos[7:], M.STAND_POSE) and np.allclose(d.ctrl, M.STAND_POSE)
    assert d.qpos[2] == pytest.approx(M.stand_height(m), abs=1e-3)
    for _ in range(round(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    rot = d.xmat[m.body("base").id].reshape(3, 3)
    assert rot[2, 2] > math.cos(math.radians(5))  # within 5° of level
    assert 0.25 < d.qpos[2] < 0.34
    assert np.linalg.norm(d.qvel[:3]) < 0.05
    touch = d.sensordata[M.SENSOR_FOOT_TOUCH]
    assert touch.sum() == pytest.approx(M.PUBLISHED_TOTAL_MASS * 9.81, rel=0.05)
    assert d.sensordata[M.SENSOR_BASE_TOUCH][0] == 0.0


def test_sensor_layout(flat_model):
    """The sensordata slices of model.py name the sensors of go2.xml in order."""
    m = flat_model
    assert m.nsensordata == M.N_SENSORDATA
    names = [m.sensor(i).name for i in range(m.nsensor)]
    assert names[:5] == ["FL_touch", "FR_touch", "RL_touch", "RR_touch", "base_touch"]
    assert m.sensor_adr[m.sensor("FL_pos").id] == M.SENSOR_FOOT_POS.start
    assert m.sensor_adr[m.sensor("FL_vel").id] == M.SENSOR_FOOT_VEL.start
    assert m.sensor_adr[m.sensor("FL_hip_frc").id] == M.SENSOR_TORQUE.start


def test_heightfield_rejects_bad_input():
    """HeightField validates shape, finiteness and resolution."""
    with pytest.raises(ValueError, match="heights"):
        M.HeightField(heights=np.zeros(5), resolution=0.1)
    with pytest.raises(ValueError, match="heights"):
        M.HeightField(heights=np.full((3, 3), np.nan), resolution=0.1)
    with pytest.raises(ValueError, match="resolution"):
        M.HeightField(heights=np.zeros((3, 3)), resolution=0.0)


def test_support_field_bridges_narrow_gaps_only():
    """The max over a disc fills gaps narrower than 2·radius with the rim height, keeps the floor of
    wider ones, uses a disc (not a square) footprint, extends the border and validates the radius."""
    r = 0.05
    h = np.zeros((40, 60))
    h[:, 10:16] = -0.4  # a 0.30 m gap (6 cells)
    h[:, 30:42] = -0.4  # a 0.60 m gap (12 cells)
    field = M.HeightField(heights=h, resolution=r, origin=(1.0, -2.0))
    sup = M.support_field(field, 0.2)
    assert sup.heights.shape == h.shape and sup.resolution == r and sup.origin == (1.0, -2.0)
    assert (sup.heights[:, :30] == 0.0).all()  # the narrow gap is bridged to the rim
    assert (sup.heights[:, 35:37] == -0.4).all()  # the wide gap's middle keeps its floor
    assert (sup.heights[:, 30:34] == 0.0).all() and (sup.heights[:, 34] == -0.4).all()  # rim within 4 cells
    assert (sup.heights >= h).all()
    np.testing.assert_array_equal(M.support_field(field, 0.0).heights, h)
    # A single raised cell spreads over a disc of radius 4 cells: (3, 3) off it is 4.24 cells away.
    bump = np.zeros((21, 21))
    bump[10, 10] = 0.1
    s = M.support_field(M.HeightField(heights=bump, resolution=r), 0.2).heights
    assert s[10, 14] == s[14, 10] == s[13, 12] == 0.1
    assert s[13, 13] == 0.0 and s[10, 15] == 0.0
    with pytest.raises(ValueError, match="radius"):
        M.support_field(field, -0.1)
