"""Reward terms on hand-made states, and the §12 fall detector."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap.go2 import rewards as R
from leap.go2.rules import is_fall, quat_to_matrix


def test_tracking_kernels():
    """exp(−err²/0.25): perfect tracking → 1; 0.5 m/s forward error → e^−1; lateral drift counts."""
    cmd = np.array([[1.0, 0.5], [1.0, 0.5], [0.0, 0.0]])
    v = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
    assert np.allclose(R.track_lin_vel(v, cmd), [1.0, math.exp(-1.0), math.exp(-1.0)])
    assert np.allclose(R.track_ang_vel(np.array([0.5, 0.0, 0.0]), cmd), [1.0, math.exp(-1.0), 1.0])


def test_penalty_terms():
    """Squared penalties by hand."""
    assert np.allclose(R.lin_vel_z(np.array([0.0, 2.0])), [0.0, 4.0])
    assert np.allclose(R.ang_vel_xy(np.array([[1.0, 2.0, 9.0]])), [5.0])
    assert np.allclose(R.torques(np.full((1, 12), 2.0)), [48.0])
    assert np.allclose(R.joint_acc(np.ones((1, 12)), np.zeros((1, 12)), 0.5), [12 * 4.0])
    assert np.allclose(R.action_rate(np.ones((1, 12)), -np.ones((1, 12))), [48.0])
    assert np.allclose(R.orientation(np.array([[0.0, 0.0, -1.0], [0.6, 0.0, -0.8]])), [0.0, 0.36])
    assert np.allclose(R.undesired_contacts(np.array([[0.0, 5.0, 0.5, 2.0]])), [2.0])


def test_air_time_and_stride_at_touchdown():
    """Only touching-down feet count; zero for a zero command; stride saturates at |v|·T/2."""
    first = np.array([[True, False, False, True], [True, True, True, True]])
    air = np.array([[0.35, 9.0, 9.0, 0.15], [0.35, 0.35, 0.35, 0.35]])
    cmd = np.array([[1.0, 0.0], [0.0, 0.0]])
    assert np.allclose(R.feet_air_time(first, air, cmd), [(0.35 - 0.25) + (0.15 - 0.25), 0.0])
    # swings longer than AIR_TIME_MAX pay no more than one of AIR_TIME_MAX (no reward for a held-up foot)
    long = R.feet_air_time(np.ones((1, 4), bool), np.array([[0.5, 3.0, 9.0, 0.6]]), np.array([[1.0, 0.0]]))
    assert long[0] == pytest.approx(4 * (R.AIR_TIME_MAX - 0.25))
    strides = np.array([[0.1, 9.0, 9.0, 0.5], [0.3, 0.3, 0.3, 0.3]])
    # target = 1.0 · 0.5 / 2 = 0.25 m: 0.1/0.25 + min(0.5/0.25, 1)
    assert np.allclose(R.stride(first, strides, cmd), [0.4 + 1.0, 0.0])
    back = R.stride(
        np.array([[True, False, False, False]]), np.array([[-0.1, 0, 0, 0]]), np.array([[1.0, 0.0]])
    )
    assert back[0] == pytest.approx(-0.4)


def test_foot_clearance():
    """(h − 0.08)² weighted by horizontal foot speed: planted feet (speed 0) cost nothing."""
    h = np.array([[0.08, 0.0, 0.18, 0.0]])
    speed = np.array([[1.0, 0.0, 2.0, 0.5]])
    assert np.allclose(R.foot_clearance(h, speed), [0.0 + 0.0 + 0.01 * 2.0 + 0.0064 * 0.5])


def test_trot_phase():
    """Either diagonal pair alone on the ground → 1; pronk, pace, bound, flight, and every three- or
    one-legged stance → 0 (a three-legged stance must not pay: it was the exploit of docs/go2.md)."""
    c = np.array(list(np.ndindex(2, 2, 2, 2)), bool)  # all 16 contact states, FL FR RL RR
    cmd = np.tile([0.5, 0.0], (16, 1))
    trot_states = {(True, False, False, True), (False, True, True, False)}
    expected = [1.0 if tuple(row) in trot_states else 0.0 for row in c.tolist()]
    assert np.array_equal(R.trot(c, cmd), expected)
    assert np.allclose(R.trot(c, np.zeros((16, 2))), 0.0)


def test_stand_still():
    """Σ|q − q_stand| only without a command."""
    q = np.zeros((2, 12))
    q[:, 0] = 0.2
    cmd = np.array([[0.0, 0.0], [0.5, 0.0]])
    assert np.allclose(R.stand_still(q, np.zeros(12), cmd), [0.2, 0.0])


def _gravity_for_roll(angle):
    quat = np.array([[math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]])
    rot = quat_to_matrix(quat)
    return -rot[:, 2, :]


def test_fall_detector():
    """Falls at > 60° tilt or base force > 25 % of m·g (§12); 59° and 24 % are not falls."""
    w = 150.0
    g59, g61 = _gravity_for_roll(math.radians(59)), _gravity_for_roll(math.radians(61))
    assert not is_fall(g59, np.array([0.0]), w)[0]
    assert is_fall(g61, np.array([0.0]), w)[0]
    level = np.array([[0.0, 0.0, -1.0]])
    assert not is_fall(level, np.array([0.24 * w]), w)[0]
    assert is_fall(level, np.array([0.26 * w]), w)[0]
    assert is_fall(np.array([[0.0, 0.0, 1.0]]), np.array([0.0]), w)[0]  # upside down


def test_quat_to_matrix_yaw():
    """A yaw quaternion (cos ψ/2, 0, 0, sin ψ/2) rotates +x to (cos ψ, sin ψ)."""
    psi = 0.7
    rot = quat_to_matrix(np.array([[math.cos(psi / 2), 0, 0, math.sin(psi / 2)]]))[0]
    assert np.allclose(rot @ [1, 0, 0], [math.cos(psi), math.sin(psi), 0])


def test_gait_summary_of_a_hand_made_trot():
    """A perfect 2-step trot: duty 0.5 per foot, one touchdown per 2 steps, trot fraction 1."""
    from leap.go2.evaluate import gait_summary

    a, b = [1, 0, 0, 1], [0, 1, 1, 0]
    contact = np.array([a, b] * 4, bool)
    feet = np.zeros((8, 4, 3))
    feet[:, :, 2] = np.where(contact, 0.02, 0.1)
    base = np.zeros((8, 3))
    base[:, 0] = np.arange(8) * 0.1
    g = gait_summary({"contact": contact, "feet": feet, "base": base}, dt=0.5)
    assert g["duty_factor"] == [0.5] * 4 and g["trot_fraction"] == 1.0
    # FL touches down at steps 2, 4, 6 → 3 touchdowns in 4 s; FR at 1, 3, 5, 7 → 4
    assert g["touchdowns_per_s"] == [0.75, 1.0, 1.0, 0.75]
    assert np.allclose(g["max_foot_lift_m"], 0.08) and g["distance_m"] == pytest.approx(0.7)
