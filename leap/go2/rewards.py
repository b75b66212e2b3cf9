"""Reward terms of π_loco: small pure functions of batched state arrays, each returning (N,) (§13).

Terms and default weights follow the velocity-tracking tasks of IsaacLab (``UnitreeGo2RoughEnvCfg``,
``isaaclab_tasks/manager_based/locomotion/velocity``) and mjlab (``velocity`` task), with gait shaping
for a trot: diagonal-pair synchrony, foot clearance (mjlab's ``foot_clearance`` form) and stride
length (feet air time, legged_gym's form, plus the touchdown stride). Weights live in
:class:`RewardWeights`; the environment sums ``weight · term · dt``.

Every term takes NumPy arrays (→ float64 results) or torch tensors (→ results in the inputs' float
dtype, on their device, as :class:`leap.go2.env.LocoEnv` calls them through
:func:`leap.go2.rules.reward_terms`): one body serves both, written with operators and the few
functions of :func:`array_namespace` (the torch path is tested against the NumPy one).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

TRACKING_SIGMA2 = 0.25
"""σ² of the exponential tracking kernels [(m/s)², (rad/s)²] (IsaacLab/legged_gym std = 0.5)."""
AIR_TIME_TARGET = 0.25
"""Swing duration rewarded by :func:`feet_air_time` [s] (trot at ≈ 2 Hz; IsaacLab Go2 flat: 0.5)."""
AIR_TIME_MAX = 0.5
"""Swing duration above which :func:`feet_air_time` pays no more [s] (mjlab's ``threshold_max``): with no
cap, holding a foot up for seconds and putting it down once pays more than stepping (a three-legged
stance; docs/go2.md)."""
CLEARANCE_TARGET = 0.08
"""Swing-foot height above the terrain targeted by :func:`foot_clearance` [m] (mjlab: 0.1 for Go1)."""
CLEARANCE_SUPPORT_RADIUS = 0.2
"""Radius of the disc whose highest cell is the ground of :func:`foot_clearance` [m]
(:func:`leap.go2.model.support_field`): wider than half the widest training gap (0.30 m pits), so a
foot swinging over a gap or past a plank's edge is held above the rim, not pulled down to the floor."""
STRIDE_TIME = 0.5
"""Gait period used for the stride target ``|v_cmd| · STRIDE_TIME / 2`` [s]."""


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    """Weight of every reward term (per second; multiplied by dt in the environment)."""

    track_lin_vel: float = 1.5
    """exp(−|v_xy − v_cmd|²/σ²) (IsaacLab Go2 rough: 1.5)."""
    track_ang_vel: float = 0.75
    """exp(−(ω_z − ψ̇_cmd)²/σ²) (IsaacLab Go2 rough: 0.75)."""
    lin_vel_z: float = -2.0
    """v_z² (IsaacLab: −2.0)."""
    ang_vel_xy: float = -0.05
    """ω_x² + ω_y² (IsaacLab: −0.05)."""
    torques: float = -2e-4
    """Σ τ² (IsaacLab Go2: −2e−4)."""
    joint_acc: float = -2.5e-7
    """Σ q̈² (IsaacLab: −2.5e−7)."""
    action_rate: float = -0.01
    """Σ (a_t − a_{t−1})² (IsaacLab: −0.01)."""
    orientation: float = -1.0
    """g_x² + g_y² of the projected gravity (IsaacLab flat: −2.5; rough 0; here in between)."""
    undesired_contacts: float = -1.0
    """Number of thighs in contact (IsaacLab: −1.0)."""
    feet_air_time: float = 0.5
    """Σ (min(t_air, 0.5 s) − target) at touchdown while moving (IsaacLab Go2 rough 0.01, flat 0.25)."""
    foot_clearance: float = -1.0
    """Σ (z_foot − h − target)² · |v_foot,xy| (mjlab foot_clearance)."""
    stride: float = 0.5
    """Σ min(stride/target, 1) at touchdown while moving."""
    trot: float = 0.3
    """1 while exactly one diagonal pair supports the body (trot stance phases), while moving."""
    stand_still: float = -0.5
    """Σ |q − q_stand| when the command is (near) zero (IsaacLab-style)."""
    termination: float = -5.0
    """Paid once on a fall (per step, not per second)."""

    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self))


def is_tensor(x: Any) -> bool:
    """Whether ``x`` is a torch tensor (without importing torch for NumPy callers)."""
    return type(x).__module__.startswith("torch")


def array_namespace(x: Any) -> Any:
    """The array namespace of ``x``: ``torch`` for a tensor, else ``numpy`` (exp, abs, sum(…, axis=))."""
    if is_tensor(x):
        import torch

        return torch
    return np


def _as_float(mask: Any, like: Any) -> Any:
    """A boolean/int array as floats: float64 for NumPy, the dtype of the float tensor ``like`` for torch."""
    if is_tensor(mask):
        return mask.to(like.dtype)
    return np.asarray(mask).astype(np.float64)


def _max_scalar(x: Any, c: float) -> Any:
    """Elementwise max(x, c) for a scalar c."""
    return x.clamp(min=c) if is_tensor(x) else np.maximum(x, c)


def _min_scalar(x: Any, c: float) -> Any:
    """Elementwise min(x, c) for a scalar c."""
    return x.clamp(max=c) if is_tensor(x) else np.minimum(x, c)


def track_lin_vel(v_body_xy: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Exponential kernel of the planar velocity error, commanded lateral speed 0.

    Args:
        v_body_xy: Base velocity in the yaw frame [m/s], (N, 2).
        command: (v, ψ̇), (N, 2).
    """
    err = (v_body_xy[:, 0] - command[:, 0]) ** 2 + v_body_xy[:, 1] ** 2
    return array_namespace(err).exp(-err / TRACKING_SIGMA2)


def track_ang_vel(yaw_rate: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Exponential kernel of the yaw-rate error; ``yaw_rate`` [rad/s] (N,), command (N, 2)."""
    err = (yaw_rate - command[:, 1]) ** 2
    return array_namespace(err).exp(-err / TRACKING_SIGMA2)


def lin_vel_z(v_z: np.ndarray) -> np.ndarray:
    """v_z² [(m/s)²], (N,)."""
    return v_z**2


def ang_vel_xy(omega_body: np.ndarray) -> np.ndarray:
    """ω_x² + ω_y² of the body angular velocity (N, 3) [rad/s]."""
    return omega_body[:, 0] ** 2 + omega_body[:, 1] ** 2


def torques(tau: np.ndarray) -> np.ndarray:
    """Σ τ² over the joints, tau (N, 12) [N·m]."""
    return array_namespace(tau).sum(tau**2, axis=1)


def joint_acc(qd: np.ndarray, qd_prev: np.ndarray, dt: float) -> np.ndarray:
    """Σ ((q̇ − q̇_prev)/dt)², velocities (N, 12) [rad/s], dt [s]."""
    return array_namespace(qd).sum(((qd - qd_prev) / dt) ** 2, axis=1)


def action_rate(action: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """Σ (a_t − a_{t−1})², actions (N, 12)."""
    return array_namespace(action).sum((action - prev_action) ** 2, axis=1)


def orientation(gravity_body: np.ndarray) -> np.ndarray:
    """g_x² + g_y² of the unit gravity in the body frame (N, 3): 0 when level."""
    return gravity_body[:, 0] ** 2 + gravity_body[:, 1] ** 2


def undesired_contacts(thigh_force: np.ndarray, threshold: float = 1.0) -> np.ndarray:
    """Number of thighs whose contact force exceeds ``threshold`` [N]; thigh_force (N, 4)."""
    return _as_float(array_namespace(thigh_force).sum(thigh_force > threshold, axis=1), thigh_force)


def moving(command: np.ndarray, threshold: float = 0.1) -> np.ndarray:
    """1 where the command asks for motion (|v| or |ψ̇| above ``threshold``), (N,) float."""
    xp = array_namespace(command)
    return _as_float((xp.abs(command[:, 0]) > threshold) | (xp.abs(command[:, 1]) > threshold), command)


def feet_air_time(
    first_contact: np.ndarray,
    air_time: np.ndarray,
    command: np.ndarray,
    target: float = AIR_TIME_TARGET,
    cap: float = AIR_TIME_MAX,
) -> np.ndarray:
    """Σ over feet touching down this step of (min(t_air, cap) − target) [s], zero without a motion command.

    Args:
        first_contact: Feet that touched down this step, (N, 4) bool.
        air_time: Duration of the swing that just ended [s], (N, 4).
        command: (v, ψ̇), (N, 2).
        target: Swing duration that scores zero [s].
        cap: Swing duration above which the term stops growing [s] (≥ target).
    """
    capped = _min_scalar(air_time, cap)
    return array_namespace(air_time).sum((capped - target) * first_contact, axis=1) * moving(command)


def foot_clearance(
    foot_height: np.ndarray, foot_speed_xy: np.ndarray, target: float = CLEARANCE_TARGET
) -> np.ndarray:
    """Σ (foot height above terrain − target)² · |v_foot,xy| (mjlab): swing feet should lift to ``target``.

    Args:
        foot_height: Foot sphere bottom above the support height around it [m], (N, 4): the environments
            measure it against :func:`leap.go2.model.support_field` of radius
            :data:`CLEARANCE_SUPPORT_RADIUS` (the floor directly below would put the target inside gaps).
        foot_speed_xy: Horizontal foot speed [m/s], (N, 4).
    """
    return array_namespace(foot_height).sum((foot_height - target) ** 2 * foot_speed_xy, axis=1)


def stride(
    first_contact: np.ndarray, stride_length: np.ndarray, command: np.ndarray, period: float = STRIDE_TIME
) -> np.ndarray:
    """Σ over touchdowns of min(stride / target, 1), target = |v_cmd|·period/2, while moving.

    Args:
        first_contact: Feet that touched down this step, (N, 4) bool.
        stride_length: Horizontal distance along the commanded direction covered by each foot during
            the swing that just ended [m], (N, 4) (signed: backwards counts negative).
        command: (v, ψ̇), (N, 2).
    """
    xp = array_namespace(command)
    target = _max_scalar(xp.abs(command[:, 0]) * period / 2, 0.05)
    ratio = _min_scalar(stride_length / target[:, None], 1.0)
    return xp.sum(ratio * first_contact, axis=1) * moving(command)


def trot(contact: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Trot stance reward in {0, 1}, zero without a motion command.

    1 when exactly one diagonal pair is on the ground: ``c_FL = c_RR``, ``c_FR = c_RL`` and
    ``c_FL ≠ c_FR`` (the two stance phases of a trot), else 0. Partial credit is not given: an earlier
    form paid ½ for one matching pair, which a three-legged stance with one front foot held up
    collects without ever stepping (measured: docs/go2.md). Feet order FL, FR, RL, RR; contact (N, 4)
    bool.
    """
    fl, fr, rl, rr = contact[:, 0], contact[:, 1], contact[:, 2], contact[:, 3]
    m = moving(command)
    return _as_float((fl == rr) & (fr == rl) & (fl != fr), m) * m


def stand_still(q: np.ndarray, q_stand: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Σ |q − q_stand| [rad] when the command is (near) zero, else 0; q (N, 12), q_stand (12,)."""
    xp = array_namespace(q)
    return xp.sum(xp.abs(q - q_stand), axis=1) * (1.0 - moving(command))
