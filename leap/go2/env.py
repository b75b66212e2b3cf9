"""The π_loco training environment: N Go2s on the pits/planks/steps map, twist commands, 50 Hz (§13).

Composed of parts that are tested alone: the model (:mod:`leap.go2.model`), the terrain
(:mod:`leap.go2.terrain`), the height scans (:mod:`leap.go2.scan`), the reward terms
(:mod:`leap.go2.rewards`), the fall detector (:func:`is_fall`) and a batched simulator
(:mod:`leap.go2.sim`). Arrays are NumPy, batch first.

Observation (actor, 66 = 47 + 19): base linear velocity in the body frame (3) [m/s], base angular
velocity in the body frame (3) [rad/s], projected gravity (3), joint positions relative to the stand
pose (12) [rad], joint velocities (12) [rad/s], previous action (12), twist command (v, ψ̇) (2), actor
height scan (19) [m]. Critic (190 = 47 + 136 + 7): the same proprioception and command, the critic
grid scan (136), and privileged values: friction, added mass [kg], motor strength, foot contacts (4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from leap import constants as C
from leap.constants import GRAVITY
from leap.go2 import rewards as R
from leap.go2 import scan
from leap.go2.model import (
    DECIMATION,
    FOOT_RADIUS,
    PHYSICS_DT,
    PUBLISHED_TOTAL_MASS,
    SENSOR_BASE_TOUCH,
    SENSOR_FOOT_POS,
    SENSOR_FOOT_TOUCH,
    SENSOR_FOOT_VEL,
    SENSOR_THIGH_TOUCH,
    SENSOR_TORQUE,
    STAND_POSE,
    HeightField,
    build_model,
    stand_height,
    support_field,
)
from leap.go2.terrain import KINDS, LocoTerrain, TerrainConfig, make_terrain

FALL_TILT = C.LOCO_FALL_TILT
"""Fall when the base is tilted more than 60° (§12)."""
FALL_FORCE_FRACTION = C.LOCO_FALL_CONTACT_FRACTION
"""Fall when the base–ground contact force exceeds 25 % of the body weight (§12)."""
CONTACT_THRESHOLD = 1.0
"""A foot is in contact when its normal force exceeds this [N]."""
ACTOR_OBS_DIM = 66
CRITIC_OBS_DIM = 190


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Training environment settings (defaults: the full training preset)."""

    num_envs: int = 64
    """Parallel environments N."""
    episode_s: float = 20.0
    """Episode length [s] (then a time-out, bootstrapped by PPO)."""
    command_resample_s: float = 5.0
    """A new twist command is drawn every this many seconds [s]."""
    still_fraction: float = 0.1
    """Probability that a drawn command is zero (standing)."""
    turn_fraction: float = 0.1
    """Probability that a drawn command turns on the spot (v = 0, ψ̇ ~ U[±ψ̇_max]): the navigation
    policy turns in place to face the goal, which the uniform draw asks for only rarely (|v| < 0.1 m/s
    in 11 % of draws)."""
    backward_fraction: float = 0.1
    """Probability that a drawn command walks backwards, v ~ U[V_MIN, V_MIN/2] (−0.3 … −0.15 m/s),
    ψ̇ ~ U[±ψ̇_max]. The uniform draw asks for v < −0.15 m/s in only 8 % of draws, and standing still
    there loses only 30 % of the tracking reward (σ² = 0.25), so policies trained without it stood
    still at −0.3 m/s (docs/go2.md)."""
    action_scale: float = 0.25
    """Joint target = stand pose + action_scale · action [rad] (IsaacLab Go2: 0.25)."""
    action_clip: float = 5.0
    """|action| is clipped to this before scaling."""
    friction_range: tuple[float, float] = (0.4, 1.25)
    """Sliding friction ~ U[lo, hi] per episode (legged_gym: 0.5–1.25)."""
    mass_offset_range: tuple[float, float] = (-1.0, 2.0)
    """Trunk mass offset ~ U[lo, hi] [kg] (IsaacLab Go2 rough: −1 … 3)."""
    motor_strength_range: tuple[float, float] = (0.9, 1.1)
    """Servo gain and torque-limit factor ~ U[lo, hi] (legged_gym-style motor strength)."""
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    """Map layout."""
    curriculum: bool = True
    """Move an env up a difficulty row after walking most of the commanded distance across its patch, down
    after walking less than half of it (:func:`curriculum_moves`)."""
    max_init_level: int = 1
    """Initial rows are drawn from 0 … max_init_level."""
    fixed_kinds: bool = True
    """Each env keeps one terrain kind (map column) for the whole run, env i → kind ⌊i · 4 / N⌋
    (:func:`env_kinds`), so its curriculum row tracks its competence on that kind (IsaacLab's
    ``terrain_types``). False: a random kind at every reset, with one row per env shared by all kinds
    (how the shipped π_loco was trained): an env promoted by planks and steps then met pits rows beyond
    what it could cross, and the shipped policy stops in front of gaps of 11 cm (docs/go2.md)."""
    weights: R.RewardWeights = field(default_factory=R.RewardWeights)
    """Reward weights."""
    nthread: int = 2
    """CPU simulator threads."""
    device: str = "cpu"
    """Simulator: 'cpu' (:class:`~leap.go2.sim.CpuSim`, mujoco.rollout threads), 'warp' (MuJoCo Warp on
    Warp's default device, CUDA when present) or 'warp:<warp device>' ('warp:cuda:0', 'warp:cpu')."""
    seed: int = 0
    """RNG seed of commands, spawns and randomisation."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {self.num_envs}")
        if not (
            0 <= self.still_fraction
            and 0 <= self.turn_fraction
            and 0 <= self.backward_fraction
            and self.still_fraction + self.turn_fraction + self.backward_fraction <= 1
        ):
            raise ValueError(
                "still_fraction, turn_fraction and backward_fraction must be ≥ 0 with a sum ≤ 1, got "
                f"{self.still_fraction}, {self.turn_fraction} and {self.backward_fraction}"
            )
        if not self.episode_s > 0 or not self.command_resample_s > 0:
            raise ValueError("episode_s and command_resample_s must be > 0 s")
        if not (self.device in ("cpu", "warp") or (self.device.startswith("warp:") and len(self.device) > 5)):
            raise ValueError(
                f"device must be 'cpu', 'warp' or 'warp:<warp device>' (e.g. 'warp:cuda:0'), got {self.device!r}"
            )
        for name in ("friction_range", "mass_offset_range", "motor_strength_range"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} must be (lo, hi) with lo ≤ hi, got {(lo, hi)}")

    @property
    def warp_device(self) -> str | None:
        """The Warp device of a 'warp…' simulator (None: Warp's default)."""
        return self.device[5:] if self.device.startswith("warp:") else None


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (world ← body) of unit quaternions (w, x, y, z), (N, 4) → (N, 3, 3).

    NumPy in, NumPy out; a torch tensor in, a tensor on its device out (one body for both, as the
    reward terms of :mod:`leap.go2.rewards`).
    """
    xp = R._ns(quat)
    w, x, y, z = (quat[:, i] for i in range(4))
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


CURRICULUM_MIN_WALK = 1.0
"""An env moves up a row only after walking at least this far from its spawn [m]: past the first pit
ring, two step risers or onto a plank (every patch's feature starts ≤ 0.6 m from its centre)."""
CURRICULUM_UP_FRACTION = 0.75
"""… and at least this fraction of the distance its commands asked for (or half a patch)."""
CURRICULUM_DOWN_FRACTION = 0.5
"""An env moves down a row when it walked less than this fraction of the commanded distance."""


BACKWARD_SPAN: Final = (0.5 * C.V_MIN - C.V_MIN) / (C.V_MAX - C.V_MIN)
"""Maps a U[V_MIN, V_MAX] draw onto U[V_MIN, V_MIN/2] for a backward command: V_MIN + (v − V_MIN)·span."""


def command_kinds(u: Any, cfg: EnvConfig) -> tuple[Any, Any, Any]:
    """Still / turn-on-the-spot / backward masks from one U[0, 1) draw per env (NumPy or torch):
    consecutive bands of width still_fraction, turn_fraction, backward_fraction."""
    a = cfg.still_fraction
    b = a + cfg.turn_fraction
    c = b + cfg.backward_fraction
    return u < a, (u >= a) & (u < b), (u >= b) & (u < c)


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
        The next pose, (N, 3), exact for a command held over the step; NumPy in, NumPy out, a tensor
        in, a tensor out.
    """
    xp = R._ns(odom)
    v, w = command[:, 0], command[:, 1]
    th = odom[:, 2] + 0.5 * w * dt  # the chord of an arc points along its mid heading …
    chord = v * dt * xp.sinc(w * dt / (2 * math.pi))  # … and is 2 (v/ω) sin(ω dt / 2) long
    return xp.stack(
        [odom[:, 0] + chord * xp.cos(th), odom[:, 1] + chord * xp.sin(th), odom[:, 2] + w * dt], -1
    )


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


def fall_parts(gravity_body: Any, base_force: Any, weight: Any) -> tuple[Any, Any]:
    """The two conditions of the §12 fall, apart: ``(tilted, base_contact)``, (N,) bool each.

    ``tilted``: the body z axis more than 60° from the world z axis; ``base_contact``: a normal contact
    force on the trunk/head above 25 % of the body weight. Arguments as :func:`is_fall`.
    """
    tilted = -gravity_body[:, 2] < math.cos(FALL_TILT)  # angle between body z and world z > 60°
    weight = weight if R._is_torch(weight) else np.asarray(weight)
    return tilted, base_force > FALL_FORCE_FRACTION * weight


def is_fall(gravity_body: np.ndarray, base_force: np.ndarray, weight: np.ndarray | float) -> np.ndarray:
    """The paper's fall (§12): tilt > 60° or base–ground contact force > 25 % of the body weight.

    Args:
        gravity_body: Unit gravity direction in the body frame, (N, 3) ((0, 0, −1) when level).
        base_force: Normal contact force on the trunk/head [N], (N,).
        weight: Body weight m·g [N], scalar or (N,).

    Returns:
        (N,) bool: NumPy for NumPy inputs, a tensor for tensor inputs.
    """
    tilted, contact = fall_parts(gravity_body, base_force, weight)
    return tilted | contact


class LocoEnv:
    """Vectorised π_loco environment (see the module docstring for observations).

    Args:
        config: Settings.
        terrain: The map; None → ``make_terrain(config.terrain)``.
        fixed_command: If given, (v, ψ̇) held for every env (evaluation); else sampled.
    """

    def __init__(
        self,
        config: EnvConfig,
        *,
        terrain: LocoTerrain | HeightField | None = None,
        fixed_command: tuple[float, float] | None = None,
        spawn: tuple[float, float, float] | None = None,
    ) -> None:
        self.cfg = config
        self.rng = np.random.default_rng(config.seed)
        if terrain is None:
            terrain = make_terrain(config.terrain)
        self.loco_terrain = terrain if isinstance(terrain, LocoTerrain) else None
        self.field: HeightField = terrain.field if isinstance(terrain, LocoTerrain) else terrain
        self.model = build_model(self.field)
        self.support = support_field(self.field, R.CLEARANCE_SUPPORT_RADIUS)
        """Ground of the foot-clearance reward: the highest cell within the support radius."""
        self.nominal_height = stand_height()
        if config.device == "cpu":
            from leap.go2.sim import CpuSim

            self.sim: Any = CpuSim(self.model, config.num_envs, nthread=config.nthread)
        else:
            from leap.go2.sim import WarpSim

            self.sim = WarpSim(self.model, config.num_envs, device=config.warp_device)
        self.dt = PHYSICS_DT * DECIMATION
        self.max_steps = round(config.episode_s / self.dt)
        self.resample_steps = max(1, round(config.command_resample_s / self.dt))
        self.fixed_command = fixed_command
        self.spawn = spawn
        n = config.num_envs
        self.joint_lo = self.model.jnt_range[1:, 0].copy()
        self.joint_hi = self.model.jnt_range[1:, 1].copy()
        self.base_weight = np.full(n, PUBLISHED_TOTAL_MASS * GRAVITY)
        self.action = np.zeros((n, 12))
        self.prev_action = np.zeros((n, 12))
        self.command = np.zeros((n, 2))
        self.step_count = np.zeros(n, np.int64)
        self.air_time = np.zeros((n, 4))
        self.contact = np.ones((n, 4), bool)
        self.liftoff_xy = np.zeros((n, 4, 2))
        self.qd_prev = np.zeros((n, 12))
        self.level = self.rng.integers(0, config.max_init_level + 1, n)
        self.kind = env_kinds(n) if config.fixed_kinds else self.rng.integers(0, len(KINDS), n)
        self.spawn_xy = np.zeros((n, 2))
        self.command_odom = np.zeros((n, 3))
        self._fell = np.zeros(n, bool)
        self.params = np.zeros((n, 3))  # friction, mass offset, motor strength
        self.episode_sums = {k: np.zeros(n) for k in config.weights.names()}
        self._critic_pattern = scan.critic_pattern()
        self.reset_envs(np.arange(n))
        self._sensordata = self.sim.step(np.tile(STAND_POSE, (n, 1)), 1)
        self.obs, self.critic_obs = self._observe()

    # -- episode management -------------------------------------------------------------------
    def _sample_commands(self, index: np.ndarray) -> None:
        k = len(index)
        if self.fixed_command is not None:
            self.command[index] = self.fixed_command
            return
        v = self.rng.uniform(C.V_MIN, C.V_MAX, k)
        w = self.rng.uniform(-C.YAW_RATE_MAX, C.YAW_RATE_MAX, k)
        u = self.rng.random(k)
        still, turn, back = command_kinds(u, self.cfg)
        v = np.where(back, C.V_MIN + (v - C.V_MIN) * BACKWARD_SPAN, v)
        self.command[index] = np.stack([np.where(still | turn, 0, v), np.where(still, 0, w)], axis=-1)

    def _update_curriculum(self, index: np.ndarray) -> None:
        if self.loco_terrain is None or not self.cfg.curriculum or len(index) == 0:
            return
        walked = np.linalg.norm(self.sim.qpos[index, :2] - self.spawn_xy[index], axis=1)
        commanded = np.linalg.norm(self.command_odom[index, :2], axis=1)
        up, down = curriculum_moves(walked, commanded, self._fell[index], self.loco_terrain.config.patch)
        levels = self.loco_terrain.config.levels
        lv = self.level[index] + up.astype(int) - down.astype(int)
        over = lv >= levels
        lv[over] = self.rng.integers(0, levels, over.sum())  # solved the top row: anywhere
        self.level[index] = np.clip(lv, 0, levels - 1)

    def reset_envs(self, index: np.ndarray) -> None:
        """Respawn environments ``index`` (K,): pose, commands, domain randomisation, gait memory."""
        index = np.asarray(index, np.intp)
        k = len(index)
        if k == 0:
            return
        self._update_curriculum(index)
        if self.spawn is not None:
            xy, yaw = np.tile(self.spawn[:2], (k, 1)), np.full(k, self.spawn[2])
        elif self.loco_terrain is not None:
            if not self.cfg.fixed_kinds:
                self.kind[index] = self.rng.integers(0, len(KINDS), k)
            xy = self.loco_terrain.patch_centre(self.level[index], self.kind[index])
            xy = xy + self.rng.uniform(-0.2, 0.2, (k, 2))
            yaw = self.rng.uniform(-np.pi, np.pi, k)
            planks = self.kind[index] == KINDS.index("planks")
            yaw[planks] = self.rng.integers(0, 4, planks.sum()) * 0.5 * np.pi + self.rng.uniform(
                -0.2, 0.2, planks.sum()
            )
            xy[planks] = self.loco_terrain.patch_centre(self.level[index], self.kind[index])[planks]
        else:
            xy, yaw = np.zeros((k, 2)), np.zeros(k)
        ground = self.field.height_at(xy[:, 0], xy[:, 1])
        qpos = np.zeros((k, 19))
        qpos[:, :2] = xy
        qpos[:, 2] = ground + self.nominal_height + 0.02
        qpos[:, 3] = np.cos(0.5 * yaw)
        qpos[:, 6] = np.sin(0.5 * yaw)
        qpos[:, 7:] = STAND_POSE
        self.sim.set_state(index, qpos, np.zeros((k, 18)))
        lo, hi = self.cfg.friction_range
        fr = self.rng.uniform(lo, hi, k)
        lo, hi = self.cfg.mass_offset_range
        mo = self.rng.uniform(lo, hi, k)
        lo, hi = self.cfg.motor_strength_range
        ms = self.rng.uniform(lo, hi, k)
        self.sim.set_params(index, friction=fr, mass_offset=mo, motor_strength=ms)
        self.params[index] = np.stack([fr, mo, ms], axis=-1)
        self.base_weight[index] = (PUBLISHED_TOTAL_MASS + mo) * GRAVITY
        self.spawn_xy[index] = xy
        self.command_odom[index] = 0
        self._fell[index] = False
        self.liftoff_xy[index] = xy[:, None, :]
        self.step_count[index] = 0
        self.action[index] = 0
        self.prev_action[index] = 0
        self.air_time[index] = 0
        self.contact[index] = True
        self.qd_prev[index] = 0
        self._sample_commands(index)
        for v in self.episode_sums.values():
            v[index] = 0

    # -- observation ----------------------------------------------------------------------------
    def base_frame(self) -> dict[str, np.ndarray]:
        """Base kinematics from the simulator state: pos (N, 3), rot (N, 3, 3), v_body, omega, gravity, yaw."""
        qpos, qvel = self.sim.qpos, self.sim.qvel
        rot = quat_to_matrix(qpos[:, 3:7])
        v_body = np.einsum("nji,nj->ni", rot, qvel[:, 0:3])
        gravity = -rot[:, 2, :]  # R^T (0, 0, −1): third row of R, negated
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        return {
            "pos": qpos[:, 0:3].copy(),
            "rot": rot,
            "v_body": v_body,
            "v_world": qvel[:, 0:3].copy(),
            "omega": qvel[:, 3:6].copy(),
            "gravity": gravity,
            "yaw": yaw,
            "q": qpos[:, 7:19].copy(),
            "qd": qvel[:, 6:18].copy(),
        }

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.base_frame()
        proprio = np.concatenate(
            [b["v_body"], b["omega"], b["gravity"], b["q"] - STAND_POSE, b["qd"], self.action, self.command],
            axis=1,
        )
        actor_scan = scan.height_scan(
            self.field,
            b["pos"],
            b["yaw"],
            scan.actor_pattern(self.command),
            nominal_height=self.nominal_height,
        )
        critic_scan = scan.height_scan(
            self.field, b["pos"], b["yaw"], self._critic_pattern, nominal_height=self.nominal_height
        )
        actor = np.concatenate([proprio, actor_scan], axis=1).astype(np.float32)
        critic = np.concatenate([proprio, critic_scan, self.params, self.contact], axis=1).astype(np.float32)
        return actor, critic

    # -- step ---------------------------------------------------------------------------------------
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply joint-position actions for one 20 ms control step.

        Args:
            action: (N, 12), float; target = stand pose + action_scale · clip(action).

        Returns:
            ``(obs (N, 66), critic_obs (N, 190), reward (N,), done (N,) bool, info)`` where info holds
            ``time_out`` (N,) bool, ``fall`` (N,) bool and ``episode`` (mean episode sums of finished envs).
            Finished environments are already reset in the returned observations.
        """
        n = self.cfg.num_envs
        action = np.asarray(action, np.float64)
        if action.shape != (n, 12) or not np.isfinite(action).all():
            raise ValueError(f"action must be a finite array of shape ({n}, 12), got {action.shape}")
        self.prev_action = self.action
        self.action = np.clip(action, -self.cfg.action_clip, self.cfg.action_clip)
        target = np.clip(STAND_POSE + self.cfg.action_scale * self.action, self.joint_lo, self.joint_hi)
        sd = self.sim.step(target, DECIMATION)
        self._sensordata = sd
        self.step_count += 1
        self.command_odom = advance_command_odometry(self.command_odom, self.command, self.dt)
        b = self.base_frame()
        foot_force = sd[:, :, SENSOR_FOOT_TOUCH].max(axis=1)
        base_force = sd[:, :, SENSOR_BASE_TOUCH].max(axis=1)[:, 0]
        thigh_force = sd[:, :, SENSOR_THIGH_TOUCH].max(axis=1)
        foot_pos = sd[:, -1, SENSOR_FOOT_POS].reshape(n, 4, 3)
        foot_vel = sd[:, -1, SENSOR_FOOT_VEL].reshape(n, 4, 3)
        tau = sd[:, -1, SENSOR_TORQUE]
        contact = foot_force > CONTACT_THRESHOLD
        # Gait memory: air time and stride of the swing that ends now.
        first_contact = contact & (self.air_time > 0)
        liftoff = ~contact & self.contact
        self.liftoff_xy[liftoff] = foot_pos[liftoff][:, :2]
        self.air_time += self.dt * ~contact
        air_done = self.air_time.copy()
        heading = np.stack([np.cos(b["yaw"]), np.sin(b["yaw"])], axis=-1) * np.where(
            self.command[:, :1] < 0, -1.0, 1.0
        )
        stride_len = np.einsum("nkc,nc->nk", foot_pos[:, :, :2] - self.liftoff_xy, heading)
        self.air_time[contact] = 0.0
        self.contact = contact
        support = self.support.height_at(foot_pos[..., 0], foot_pos[..., 1])
        foot_h = foot_pos[..., 2] - FOOT_RADIUS - support
        w = self.cfg.weights
        yaw_rate = (b["rot"] @ b["omega"][:, :, None])[:, 2, 0]  # world z component
        c, s = np.cos(b["yaw"]), np.sin(b["yaw"])
        v_yaw = np.stack(
            [
                c * b["v_world"][:, 0] + s * b["v_world"][:, 1],
                -s * b["v_world"][:, 0] + c * b["v_world"][:, 1],
            ],
            axis=-1,
        )
        terms = {
            "track_lin_vel": R.track_lin_vel(v_yaw, self.command),
            "track_ang_vel": R.track_ang_vel(yaw_rate, self.command),
            "lin_vel_z": R.lin_vel_z(b["v_world"][:, 2]),
            "ang_vel_xy": R.ang_vel_xy(b["omega"]),
            "torques": R.torques(tau),
            "joint_acc": R.joint_acc(b["qd"], self.qd_prev, self.dt),
            "action_rate": R.action_rate(self.action, self.prev_action),
            "orientation": R.orientation(b["gravity"]),
            "undesired_contacts": R.undesired_contacts(thigh_force),
            "feet_air_time": R.feet_air_time(first_contact, air_done, self.command),
            "foot_clearance": R.foot_clearance(foot_h, np.linalg.norm(foot_vel[..., :2], axis=-1)),
            "stride": R.stride(first_contact, stride_len, self.command),
            "trot": R.trot(contact, self.command),
            "stand_still": R.stand_still(b["q"], STAND_POSE, self.command),
        }
        self.qd_prev = b["qd"]
        fall = is_fall(b["gravity"], base_force, self.base_weight)
        reward = np.zeros(n)
        for k, v in terms.items():
            r = getattr(w, k) * v * self.dt
            reward += r
            self.episode_sums[k] += r
        reward += w.termination * fall
        self.episode_sums["termination"] += w.termination * fall
        ext = self.field.extent
        ox, oy = self.field.origin
        outside = (
            (b["pos"][:, 0] < ox + 0.5)
            | (b["pos"][:, 0] > ox + ext[0] - 0.5)
            | (b["pos"][:, 1] < oy + 0.5)
            | (b["pos"][:, 1] > oy + ext[1] - 0.5)
        )
        time_out = (self.step_count >= self.max_steps) | (outside & ~fall)
        done = fall | time_out
        info: dict[str, Any] = {
            "time_out": time_out,
            "fall": fall,
            "contact": contact,
            "terms": terms,
            "base": b,
            "foot_pos": foot_pos,
        }
        if done.any():
            idx = np.flatnonzero(done)
            info["episode"] = {k: float(v[idx].mean()) for k, v in self.episode_sums.items()}
            info["episode"]["length_s"] = float(self.step_count[idx].mean() * self.dt)
            self._fell[idx] = fall[idx]
            self.reset_envs(idx)
        resample = (self.step_count % self.resample_steps == 0) & ~done & (self.step_count > 0)
        if resample.any():
            self._sample_commands(np.flatnonzero(resample))
        self.obs, self.critic_obs = self._observe()
        return self.obs, self.critic_obs, reward, done, info

    def close(self) -> None:
        self.sim.close()
