"""The rules of the π_loco task (§12, §13): commands, curriculum, rewards, falls and episode ends.

:class:`leap.go2.env.LocoEnv` applies these to its state; the full-body navigation environment
(:mod:`leap.go2.fullbody`) uses the fall and the rotation. Every function takes NumPy arrays
(→ NumPy results) or torch tensors (→ tensors of the inputs' dtype, on their device): one body
serves both, written with operators and the namespace functions of :func:`leap.go2.rewards.array_namespace`.
The reward terms themselves are :mod:`leap.go2.rewards`; :func:`reward_terms` says which state feeds each.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from leap import constants as C
from leap.go2 import rewards as R
from leap.go2.terrain import KINDS

FALL_TILT = C.LOCO_FALL_TILT
"""Fall when the base is tilted more than 60° (§12)."""
FALL_FORCE_FRACTION = C.LOCO_FALL_CONTACT_FRACTION
"""Fall when the base–ground contact force exceeds 25 % of the body weight (§12)."""
CONTACT_THRESHOLD = 1.0
"""A foot is in contact when its normal force exceeds this [N]."""
MAP_MARGIN = 0.5
"""An episode ends (a time-out, bootstrapped) when the base comes this close to the map's edge [m]."""
SPAWN_JITTER = 0.2
"""Spawns lie within ± this of the patch centre in x and y [m] (exactly the centre on planks)."""
PLANK_YAW_JITTER = 0.2
"""On planks a spawn faces along one of the four planks ± this [rad]."""
SPAWN_CLEARANCE = 0.02
"""A respawned robot's feet start this high above the ground under its base [m]."""

CURRICULUM_MIN_WALK = 1.0
"""An env moves up a row only after walking at least this far from its spawn [m]: past the first pit
ring, two step risers or onto a plank (every patch's feature starts ≤ 0.6 m from its centre)."""
CURRICULUM_UP_FRACTION = 0.75
"""… and at least this fraction of the distance its commands asked for (or half a patch)."""
CURRICULUM_DOWN_FRACTION = 0.5
"""An env moves down a row when it walked less than this fraction of the commanded distance."""

BACKWARD_SPAN: Final = (0.5 * C.V_MIN - C.V_MIN) / (C.V_MAX - C.V_MIN)
"""Maps a U[V_MIN, V_MAX] draw onto U[V_MIN, V_MIN/2] for a backward command: V_MIN + (v − V_MIN)·span."""


def quat_to_matrix(quat: Any) -> Any:
    """Rotation matrices (world ← body) of unit quaternions (w, x, y, z), (N, 4) → (N, 3, 3)."""
    xp = R.array_namespace(quat)
    w, x, y, z = (quat[:, i] for i in range(4))
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


# -- commands ---------------------------------------------------------------------------------------
def command_kinds(u: Any, cfg: Any) -> tuple[Any, Any, Any]:
    """Still / turn-on-the-spot / backward masks from one U[0, 1) draw per env: consecutive bands of
    width ``cfg.still_fraction``, ``cfg.turn_fraction``, ``cfg.backward_fraction`` (an EnvConfig)."""
    a = cfg.still_fraction
    b = a + cfg.turn_fraction
    c = b + cfg.backward_fraction
    return u < a, (u >= a) & (u < b), (u >= b) & (u < c)


def draw_commands(v: Any, w: Any, u: Any, cfg: Any) -> Any:
    """Twist commands (v, ψ̇), (N, 2), from three draws per env (§13 ranges, :class:`EnvConfig` mix).

    Args:
        v: (N,) forward speeds ~ U[V_MIN, V_MAX] [m/s].
        w: (N,) yaw rates ~ U[−YAW_RATE_MAX, YAW_RATE_MAX] [rad/s].
        u: (N,) U[0, 1) draws choosing the kind (:func:`command_kinds`): zero with ``still_fraction``,
            v = 0 with ``turn_fraction``, v mapped onto U[V_MIN, V_MIN/2] with ``backward_fraction``.
        cfg: The environment's settings (an EnvConfig).
    """
    xp = R.array_namespace(v)
    still, turn, back = command_kinds(u, cfg)
    v = xp.where(back, C.V_MIN + (v - C.V_MIN) * BACKWARD_SPAN, v)
    zero = xp.zeros_like(v)
    return xp.stack([xp.where(still | turn, zero, v), xp.where(still, zero, w)], -1)


def advance_command_odometry(odom: Any, command: Any, dt: float) -> Any:
    """One control step of the pose a robot would reach by following its twist commands exactly.

    The curriculum compares the distance walked with this, not with |v|·t: commands change every
    ``command_resample_s`` and carry a yaw rate, so the commanded path is a chain of arcs whose end can
    lie much closer to the spawn than its length (a 1 m/s, 1.5 rad/s command circles within 1.3 m).

    Args:
        odom: (N, 3) pose (x [m], y [m], θ [rad]) in the spawn frame (zeros at reset).
        command: (N, 2) twist (v [m/s], ψ̇ [rad/s]).
        dt: Control period [s].

    Returns:
        The next pose, (N, 3), exact for a command held over the step.
    """
    xp = R.array_namespace(odom)
    v, w = command[:, 0], command[:, 1]
    th = odom[:, 2] + 0.5 * w * dt  # the chord of an arc points along its mid heading …
    chord = v * dt * xp.sinc(w * dt / (2 * math.pi))  # … and is 2 (v/ω) sin(ω dt / 2) long
    return xp.stack(
        [odom[:, 0] + chord * xp.cos(th), odom[:, 1] + chord * xp.sin(th), odom[:, 2] + w * dt], -1
    )


# -- curriculum -------------------------------------------------------------------------------------
def env_kinds(num_envs: int) -> np.ndarray:
    """The fixed terrain kind of each env (``EnvConfig.fixed_kinds``): ⌊i · len(KINDS) / N⌋, (N,) int64 —
    contiguous, equal-as-possible blocks, as IsaacLab's terrain-type assignment."""
    return np.arange(num_envs, dtype=np.int64) * len(KINDS) // num_envs


def curriculum_moves(walked: Any, commanded: Any, fell: Any, patch: float) -> tuple[Any, Any]:
    """Row changes of finished episodes (IsaacLab's ``terrain_levels_vel`` rule, on commanded distance).

    Args:
        walked: (N,) distance of the base from its spawn at the episode's end [m].
        commanded: (N,) distance of the command odometry's end from the spawn [m]
            (:func:`advance_command_odometry`).
        fell: (N,) bool, the episode ended in a fall.
        patch: Patch side [m].

    Returns:
        ``(up, down)``, (N,) bool each, never both: up when the robot did not fall and walked
        ≥ ``CURRICULUM_MIN_WALK`` and ≥ min(½ patch, ``CURRICULUM_UP_FRACTION`` · commanded); down when
        it walked < ``CURRICULUM_DOWN_FRACTION`` · commanded.
    """
    target = (CURRICULUM_UP_FRACTION * commanded).clip(max=0.5 * patch)
    up = ~fell & (walked >= CURRICULUM_MIN_WALK) & (walked >= target)
    down = (walked < CURRICULUM_DOWN_FRACTION * commanded) & ~up
    return up, down


# -- falls and episode ends -------------------------------------------------------------------------
def fall_parts(gravity_body: Any, base_force: Any, weight: Any) -> tuple[Any, Any]:
    """The two conditions of the §12 fall, apart: ``(tilted, base_contact)``, (N,) bool each.

    ``tilted``: the body z axis more than 60° from the world z axis; ``base_contact``: a normal contact
    force on the trunk/head above 25 % of the body weight. Arguments as :func:`is_fall`.
    """
    tilted = -gravity_body[:, 2] < math.cos(FALL_TILT)  # angle between body z and world z > 60°
    weight = weight if R.is_tensor(weight) else np.asarray(weight)
    return tilted, base_force > FALL_FORCE_FRACTION * weight


def is_fall(gravity_body: Any, base_force: Any, weight: Any) -> Any:
    """The paper's fall (§12): tilt > 60° or base–ground contact force > 25 % of the body weight.

    Args:
        gravity_body: Unit gravity direction in the body frame, (N, 3) ((0, 0, −1) when level).
        base_force: Normal contact force on the trunk/head [N], (N,).
        weight: Body weight m·g [N], scalar or (N,).

    Returns:
        (N,) bool.
    """
    tilted, contact = fall_parts(gravity_body, base_force, weight)
    return tilted | contact


def outside_map(pos: Any, origin: tuple[float, float], extent: tuple[float, float]) -> Any:
    """(N,) bool: the base position (N, ≥ 2) [m] lies within :data:`MAP_MARGIN` of the map's edge."""
    ox, oy = origin
    return (
        (pos[:, 0] < ox + MAP_MARGIN)
        | (pos[:, 0] > ox + extent[0] - MAP_MARGIN)
        | (pos[:, 1] < oy + MAP_MARGIN)
        | (pos[:, 1] > oy + extent[1] - MAP_MARGIN)
    )


def episode_ends(fall: Any, step_count: Any, max_steps: int, outside: Any) -> tuple[Any, Any]:
    """``(time_out, done)``, (N,) bool: a time-out (a truncation, bootstrapped by PPO) after
    ``max_steps`` control steps or when the base leaves the map without falling; done = fall or time-out."""
    time_out = (step_count >= max_steps) | (outside & ~fall)
    return time_out, fall | time_out


# -- rewards ------------------------------------------------------------------------------------------
def reward_terms(
    base: dict[str, Any],
    command: Any,
    *,
    action: Any,
    prev_action: Any,
    qd_prev: Any,
    stand: Any,
    dt: float,
    tau: Any,
    thigh_force: Any,
    contact: Any,
    first_contact: Any,
    air_time: Any,
    stride_len: Any,
    foot_height: Any,
    foot_speed: Any,
) -> dict[str, Any]:
    """The reward terms of one control step, ``{name: (N,)}`` in :class:`leap.go2.rewards.RewardWeights`
    order (without ``termination``); the environment adds ``weight · term · dt`` and the fall penalty.

    Args:
        base: Base kinematics after the step (``LocoEnv.base_frame``: rot, v_world, omega, gravity,
            yaw, q, qd).
        command: (N, 2) twist commands.
        action, prev_action: (N, 12) clipped actions of this and the previous step.
        qd_prev: (N, 12) joint velocities after the previous step.
        stand: (12,) stand pose [rad].
        dt: Control period [s].
        tau: (N, 12) joint torques [N·m].
        thigh_force: (N, 4) thigh contact forces [N].
        contact: (N, 4) foot contacts now; ``first_contact`` those touching down this step.
        air_time: (N, 4) swing durations up to this step [s] (before touchdowns reset them).
        stride_len: (N, 4) stride of each foot along the heading since its lift-off [m].
        foot_height: (N, 4) foot height above the support ground [m].
        foot_speed: (N, 4) horizontal foot speeds [m/s].
    """
    xp = R.array_namespace(command)
    b = base
    yaw_rate = (b["rot"] @ b["omega"][:, :, None])[:, 2, 0]  # world z component
    c, s = xp.cos(b["yaw"]), xp.sin(b["yaw"])
    vw = b["v_world"]
    v_yaw = xp.stack([c * vw[:, 0] + s * vw[:, 1], -s * vw[:, 0] + c * vw[:, 1]], -1)
    return {
        "track_lin_vel": R.track_lin_vel(v_yaw, command),
        "track_ang_vel": R.track_ang_vel(yaw_rate, command),
        "lin_vel_z": R.lin_vel_z(vw[:, 2]),
        "ang_vel_xy": R.ang_vel_xy(b["omega"]),
        "torques": R.torques(tau),
        "joint_acc": R.joint_acc(b["qd"], qd_prev, dt),
        "action_rate": R.action_rate(action, prev_action),
        "orientation": R.orientation(b["gravity"]),
        "undesired_contacts": R.undesired_contacts(thigh_force),
        "feet_air_time": R.feet_air_time(first_contact, air_time, command),
        "foot_clearance": R.foot_clearance(foot_height, foot_speed),
        "stride": R.stride(first_contact, stride_len, command),
        "trot": R.trot(contact, command),
        "stand_still": R.stand_still(b["q"], stand, command),
    }
