"""The π_loco training environment: N Go2s on the pits/planks/steps map, twist commands, 50 Hz (§13).

:class:`LocoEnv` runs on either simulator of :mod:`leap.go2.sim` — CPU MuJoCo (:class:`~leap.go2.sim.CpuSim`,
``EnvConfig.device = 'cpu'``) or MuJoCo Warp (:class:`~leap.go2.sim.WarpSim`, ``'warp…'``) — with every
array a torch tensor on the simulator's device: float64 on the CPU simulator, float32 on Warp (its
state is float32). It composes parts that are tested alone: the model (:mod:`leap.go2.model`), the
terrain (:mod:`leap.go2.terrain`), the height scans (:mod:`leap.go2.scan`) and the task's rules —
commands, curriculum, reward terms, fall and episode ends (:mod:`leap.go2.rules`, with the terms of
:mod:`leap.go2.rewards`).

Observation (actor, 66 = 47 + 19): base linear velocity in the body frame (3) [m/s], base angular
velocity in the body frame (3) [rad/s], projected gravity (3), joint positions relative to the stand
pose (12) [rad], joint velocities (12) [rad/s], previous action (12), twist command (v, ψ̇) (2), actor
height scan (19) [m]. Critic (190 = 47 + 136 + 7): the same proprioception and command, the critic
grid scan (136), and privileged values: friction, added mass [kg], motor strength, foot contacts (4).
Both are float32.

No host synchronisation in :meth:`LocoEnv.step` on MuJoCo Warp (on a GPU the step only queues
kernels): control flow never depends on tensor values. (On the CPU simulator, where a host read is
free, a step without episode ends skips the resets.) Resets are ``torch.where`` writes over all environments
(``reset_envs`` takes a bool mask (N,); every random draw is made for all N envs and used where the
mask is set), random numbers come from a ``torch.Generator`` on the device seeded from
``config.seed``, Warp's buffer overflows accumulate on the device (``sim.check_overflow()``, once per
PPO iteration) and the episode statistics of finished envs accumulate on the device
(:meth:`LocoEnv.pop_episode_stats`, once per iteration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from leap import constants as C
from leap.go2 import rewards as R
from leap.go2 import rules, scan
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
    height_at_torch,
    stand_height,
    support_field,
)
from leap.go2.terrain import KINDS, LocoTerrain, TerrainConfig, make_terrain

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
    after walking less than half of it (:func:`leap.go2.rules.curriculum_moves`)."""
    max_init_level: int = 1
    """Initial rows are drawn from 0 … max_init_level."""
    fixed_kinds: bool = True
    """Each env keeps one terrain kind (map column) for the whole run, env i → kind ⌊i · 4 / N⌋
    (:func:`leap.go2.rules.env_kinds`), so its curriculum row tracks its competence on that kind (IsaacLab's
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


class LocoEnv:
    """Vectorised π_loco environment (module docstring), all state as tensors on the simulator's device.

    Args:
        config: Settings; ``config.device`` picks the simulator ('cpu', 'warp', 'warp:<device>').
        terrain: The map; None → ``make_terrain(config.terrain)``.
        fixed_command: If given, (v [m/s], ψ̇ [rad/s]) held for every env; else sampled (§13 ranges).
        spawn: If given, (x [m], y [m], yaw [rad]) of every spawn; else patch centres of the curriculum.

    Attributes:
        obs: Actor observations, (N, 66) float32.
        critic_obs: Critic observations, (N, 190) float32.
        sim: The simulator (:class:`~leap.go2.sim.CpuSim` or :class:`~leap.go2.sim.WarpSim`).
        device: The torch device of every tensor (the simulator's).
        dtype: float64 on the CPU simulator, float32 on MuJoCo Warp.
        host_reads: True on the CPU simulator: :meth:`step` may read tensors on the host (free there) to
            skip work; False on Warp, whose step never synchronises.
        generator: The ``torch.Generator`` of all random draws (on ``device``).
        level, kind: Curriculum row and terrain column of every env, (N,) int64.
        command: Twist commands (v, ψ̇), (N, 2).
        step_count: Control steps since each env's reset, (N,) int64.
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
        if terrain is None:
            terrain = make_terrain(config.terrain)
        self.loco_terrain = terrain if isinstance(terrain, LocoTerrain) else None
        self.field: HeightField = terrain.field if isinstance(terrain, LocoTerrain) else terrain
        self.model = build_model(self.field)
        self.nominal_height = stand_height()
        if config.device == "cpu":
            from leap.go2.sim import CpuSim

            self.sim: Any = CpuSim(self.model, config.num_envs, nthread=config.nthread)
            self.dtype = torch.float64
            self.host_reads = True
        else:
            from leap.go2.sim import WarpSim

            self.sim = WarpSim(self.model, config.num_envs, device=config.warp_device)
            self.dtype = torch.float32
            self.host_reads = False
        self.device = dev = self.sim.torch_device
        self.generator = torch.Generator(device=dev)
        self.generator.manual_seed(config.seed)
        self.dt = PHYSICS_DT * DECIMATION
        self.max_steps = round(config.episode_s / self.dt)
        self.resample_steps = max(1, round(config.command_resample_s / self.dt))
        self.fixed_command = fixed_command
        self.spawn = spawn
        n = config.num_envs

        def const(x: Any) -> Tensor:
            return torch.as_tensor(np.asarray(x, np.float64), dtype=self.dtype, device=dev)

        self._heights = const(self.field.heights)
        self._support = const(support_field(self.field, R.CLEARANCE_SUPPORT_RADIUS).heights)
        """Ground of the foot-clearance reward: the highest cell within the support radius."""
        self._stand = const(STAND_POSE)
        self._joint_lo = const(self.model.jnt_range[1:, 0])
        self._joint_hi = const(self.model.jnt_range[1:, 1])
        self._critic_pattern = const(scan.critic_pattern())
        # Constants of the spawns and commands, uploaded once (no host→device copy inside step).
        self._fixed_command = None if fixed_command is None else const(fixed_command).expand(n, 2)
        self._spawn_xy = None if spawn is None else const(spawn[:2]).expand(n, 2)
        self._spawn_yaw = None if spawn is None else const(spawn[2]).expand(n)
        self.base_weight = self._zeros(n) + PUBLISHED_TOTAL_MASS * C.GRAVITY
        self.action = self._zeros(n, 12)
        self.prev_action = self._zeros(n, 12)
        self.command = self._zeros(n, 2)
        self.step_count = torch.zeros(n, dtype=torch.int64, device=dev)
        self.air_time = self._zeros(n, 4)
        self.contact = torch.ones((n, 4), dtype=torch.bool, device=dev)
        self.liftoff_xy = self._zeros(n, 4, 2)
        self.qd_prev = self._zeros(n, 12)
        self.level = self._randint(0, config.max_init_level + 1, (n,))
        if config.fixed_kinds:
            self.kind = torch.as_tensor(rules.env_kinds(n), device=dev)
        else:
            self.kind = self._randint(0, len(KINDS), (n,))
        self.spawn_xy = self._zeros(n, 2)
        self.command_odom = self._zeros(n, 3)
        self._fell = torch.zeros(n, dtype=torch.bool, device=dev)
        self.params = self._zeros(n, 3)  # friction, mass offset, motor strength
        # Per-term weights · dt as one vector (the terms in RewardWeights order; termination last, per step).
        self._names = (*(k for k in config.weights.names() if k != "termination"), "termination")
        self._wdt = const([getattr(config.weights, k) * self.dt for k in self._names[:-1]])
        self._sums = self._zeros(n, len(self._names))  # running episode sums, (N, terms)
        self._ep_acc = torch.zeros(len(self._names), dtype=torch.float64, device=dev)
        self._ep_len = torch.zeros((), dtype=torch.float64, device=dev)
        self._ep_count = torch.zeros((), dtype=torch.int64, device=dev)
        self.reset_envs(torch.ones(n, dtype=torch.bool, device=dev))
        self.sim.step_torch(self._stand.expand(n, 12).contiguous(), 1)
        self.obs, self.critic_obs = self._observe()

    # -- random draws (all on the device generator) -------------------------------------------------
    def _zeros(self, *shape: int) -> Tensor:
        return torch.zeros(shape, dtype=self.dtype, device=self.device)

    def _uniform(self, lo: float, hi: float, shape: tuple[int, ...]) -> Tensor:
        u = torch.rand(shape, generator=self.generator, device=self.device, dtype=self.dtype)
        return lo + (hi - lo) * u

    def _randint(self, lo: int, hi: int, shape: tuple[int, ...]) -> Tensor:
        return torch.randint(lo, hi, shape, generator=self.generator, device=self.device)

    # -- episode management -------------------------------------------------------------------
    def _sample_commands(self, mask: Tensor) -> None:
        """New commands where ``mask`` (N,) bool (:func:`leap.go2.rules.draw_commands`)."""
        n = self.cfg.num_envs
        if self._fixed_command is not None:
            new = self._fixed_command
        else:
            v = self._uniform(C.V_MIN, C.V_MAX, (n,))
            w = self._uniform(-C.YAW_RATE_MAX, C.YAW_RATE_MAX, (n,))
            u = torch.rand(n, generator=self.generator, device=self.device, dtype=self.dtype)
            new = rules.draw_commands(v, w, u, self.cfg)
        self.command = torch.where(mask[:, None], new, self.command)

    def _patch_centre(self, level: Tensor, kind: Tensor) -> Tensor:
        """:meth:`LocoTerrain.patch_centre` as a tensor: world xy [m] (N, 2) of patch (level, kind)."""
        p = self.loco_terrain.config.patch
        return torch.stack([(kind + 0.5) * p, (level + 0.5) * p], dim=-1).to(self.dtype)

    def _update_curriculum(self, mask: Tensor) -> None:
        if self.loco_terrain is None or not self.cfg.curriculum:
            return
        walked = torch.linalg.vector_norm(self.sim.torch["qpos"][:, :2].to(self.dtype) - self.spawn_xy, dim=1)
        commanded = torch.linalg.vector_norm(self.command_odom[:, :2], dim=1)
        up, down = rules.curriculum_moves(walked, commanded, self._fell, self.loco_terrain.config.patch)
        levels = self.loco_terrain.config.levels
        lv = self.level + up.long() - down.long()
        lv = torch.where(lv >= levels, self._randint(0, levels, lv.shape), lv)  # solved the top: anywhere
        self.level = torch.where(mask, lv.clamp(0, levels - 1), self.level)

    def reset_envs(self, mask: Tensor) -> None:
        """Respawn the environments where ``mask`` (N,) bool is set: pose, commands, randomisation, gait memory.

        Masked writes over all N envs; the other envs' state (and their simulator worlds) are untouched.
        """
        n = self.cfg.num_envs
        if mask.dtype != torch.bool or tuple(mask.shape) != (n,):
            raise ValueError(
                f"mask must be a bool tensor of shape ({n},), got {mask.dtype} {tuple(mask.shape)}"
            )
        self._update_curriculum(mask)
        if self._spawn_xy is not None:
            xy, yaw = self._spawn_xy, self._spawn_yaw
        elif self.loco_terrain is not None:
            if not self.cfg.fixed_kinds:
                self.kind = torch.where(mask, self._randint(0, len(KINDS), (n,)), self.kind)
            centre = self._patch_centre(self.level, self.kind)
            jitter = rules.SPAWN_JITTER
            xy = centre + self._uniform(-jitter, jitter, (n, 2))
            yaw = self._uniform(-math.pi, math.pi, (n,))
            planks = self.kind == KINDS.index("planks")
            plank_yaw = self._randint(0, 4, (n,)) * (0.5 * math.pi) + self._uniform(
                -rules.PLANK_YAW_JITTER, rules.PLANK_YAW_JITTER, (n,)
            )
            yaw = torch.where(planks, plank_yaw, yaw)
            xy = torch.where(planks[:, None], centre, xy)
        else:
            xy, yaw = self._zeros(n, 2), self._zeros(n)
        ground = height_at_torch(self._heights, self.field.resolution, self.field.origin, xy[:, 0], xy[:, 1])
        qpos = torch.cat(
            [
                xy,
                (ground + self.nominal_height + rules.SPAWN_CLEARANCE)[:, None],
                torch.cos(0.5 * yaw)[:, None],
                self._zeros(n, 2),
                torch.sin(0.5 * yaw)[:, None],
                self._stand.expand(n, 12),
            ],
            dim=1,
        )
        self.sim.set_state_where(mask, qpos, self._zeros(n, 18))
        fr = self._uniform(*self.cfg.friction_range, (n,))
        mo = self._uniform(*self.cfg.mass_offset_range, (n,))
        ms = self._uniform(*self.cfg.motor_strength_range, (n,))
        self.sim.set_params_where(mask, friction=fr, mass_offset=mo, motor_strength=ms)
        m1, m2 = mask[:, None], mask[:, None, None]
        self.params = torch.where(m1, torch.stack([fr, mo, ms], dim=-1), self.params)
        self.base_weight = torch.where(mask, (PUBLISHED_TOTAL_MASS + mo) * C.GRAVITY, self.base_weight)
        self.spawn_xy = torch.where(m1, xy, self.spawn_xy)
        self.command_odom = self.command_odom.masked_fill(m1, 0.0)
        self._fell = self._fell & ~mask
        self.liftoff_xy = torch.where(m2, xy[:, None, :], self.liftoff_xy)
        self.step_count = self.step_count.masked_fill(mask, 0)
        self.action = self.action.masked_fill(m1, 0.0)
        self.prev_action = self.prev_action.masked_fill(m1, 0.0)
        self.air_time = self.air_time.masked_fill(m1, 0.0)
        self.contact = self.contact | m1
        self.qd_prev = self.qd_prev.masked_fill(m1, 0.0)
        self._sample_commands(mask)
        self._sums = self._sums.masked_fill(mask[:, None], 0.0)

    # -- observation ----------------------------------------------------------------------------
    def base_frame(self) -> dict[str, Tensor]:
        """Base kinematics (copies, in :attr:`dtype`): pos (N, 3), rot (N, 3, 3), v_body, v_world, omega,
        gravity (N, 3), yaw (N,), q, qd (N, 12)."""
        t = self.sim.torch
        qpos, qvel = t["qpos"].to(self.dtype, copy=True), t["qvel"].to(self.dtype, copy=True)
        rot = rules.quat_to_matrix(qpos[:, 3:7])
        v_body = torch.einsum("nji,nj->ni", rot, qvel[:, 0:3])
        return {
            "pos": qpos[:, 0:3],
            "rot": rot,
            "v_body": v_body,
            "v_world": qvel[:, 0:3],
            "omega": qvel[:, 3:6],
            "gravity": -rot[:, 2, :],  # R^T (0, 0, −1): third row of R, negated
            "yaw": torch.atan2(rot[:, 1, 0], rot[:, 0, 0]),
            "q": qpos[:, 7:19],
            "qd": qvel[:, 6:18],
        }

    def _scan(self, b: dict[str, Tensor], pattern: Tensor) -> Tensor:
        f = self.field
        return scan.height_scan_torch(
            self._heights,
            f.resolution,
            f.origin,
            b["pos"],
            b["yaw"],
            pattern,
            nominal_height=self.nominal_height,
        )

    def _proprio(self, b: dict[str, Tensor]) -> Tensor:
        return torch.cat(
            [b["v_body"], b["omega"], b["gravity"], b["q"] - self._stand, b["qd"], self.action, self.command],
            dim=1,
        )

    def _critic(self, b: dict[str, Tensor], proprio: Tensor) -> Tensor:
        return torch.cat(
            [proprio, self._scan(b, self._critic_pattern), self.params, self.contact.to(self.dtype)], dim=1
        ).float()

    def _observe(self, b: dict[str, Tensor] | None = None) -> tuple[Tensor, Tensor]:
        """(actor, critic) observations of the current state; ``b``: its :meth:`base_frame` if known."""
        b = self.base_frame() if b is None else b
        proprio = self._proprio(b)
        actor = torch.cat([proprio, self._scan(b, scan.actor_pattern_torch(self.command))], dim=1).float()
        return actor, self._critic(b, proprio)

    # -- step ---------------------------------------------------------------------------------------
    def step(self, action: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]:
        """Apply joint-position actions for one 20 ms control step, without a host synchronisation.

        Args:
            action: (N, 12) tensor; target = stand pose + action_scale · clip(action) [rad]. Not checked
                for finiteness (that would synchronise).

        Returns:
            ``(obs (N, 66), critic_obs (N, 190), reward (N,), done (N,) bool, info)``; info holds
            ``time_out`` (a truncation: bootstrapped by PPO), ``fall``, ``contact`` (N, 4) bool,
            ``terms`` (per-term values (N,)), ``base`` (:meth:`base_frame` after the physics, before
            resets), ``foot_pos`` (N, 4, 3) and ``final_critic_obs`` (N, 190), the critic observation
            of the state the step reached, before resets (what a time-out bootstraps from). Finished
            environments are already reset in the returned observations (and in :attr:`command`);
            their episode sums and lengths are added to the accumulators of :meth:`pop_episode_stats`.

        Raises:
            ValueError: ``action`` is not an (N, 12) tensor.
        """
        n = self.cfg.num_envs
        if not isinstance(action, Tensor) or tuple(action.shape) != (n, 12):
            raise ValueError(
                f"action must be a tensor of shape ({n}, 12), got {getattr(action, 'shape', action)}"
            )
        action = action.to(self.device, self.dtype)
        self.prev_action = self.action
        self.action = action.clamp(-self.cfg.action_clip, self.cfg.action_clip)
        target = torch.clamp(
            self._stand + self.cfg.action_scale * self.action, self._joint_lo, self._joint_hi
        )
        sd = self.sim.step_torch(target.contiguous(), DECIMATION).to(self.dtype)  # (nstep, N, 45)
        self.step_count = self.step_count + 1
        self.command_odom = rules.advance_command_odometry(self.command_odom, self.command, self.dt)
        b = self.base_frame()
        foot_force = sd[:, :, SENSOR_FOOT_TOUCH].amax(dim=0)
        base_force = sd[:, :, SENSOR_BASE_TOUCH].amax(dim=0)[:, 0]
        thigh_force = sd[:, :, SENSOR_THIGH_TOUCH].amax(dim=0)
        foot_pos = sd[-1, :, SENSOR_FOOT_POS].reshape(n, 4, 3).clone()
        foot_vel = sd[-1, :, SENSOR_FOOT_VEL].reshape(n, 4, 3).clone()
        tau = sd[-1, :, SENSOR_TORQUE].clone()
        contact = foot_force > rules.CONTACT_THRESHOLD
        # Gait memory: air time and stride of the swing that ends now.
        first_contact = contact & (self.air_time > 0)
        liftoff = ~contact & self.contact
        self.liftoff_xy = torch.where(liftoff[..., None], foot_pos[..., :2], self.liftoff_xy)
        self.air_time = self.air_time + self.dt * (~contact).to(self.dtype)
        air_done = self.air_time
        sign = torch.where(self.command[:, :1] < 0, -1.0, 1.0).to(self.dtype)
        heading = torch.stack([torch.cos(b["yaw"]), torch.sin(b["yaw"])], dim=-1) * sign
        stride_len = torch.einsum("nkc,nc->nk", foot_pos[:, :, :2] - self.liftoff_xy, heading)
        self.air_time = self.air_time.masked_fill(contact, 0.0)
        self.contact = contact
        f = self.field
        support = height_at_torch(self._support, f.resolution, f.origin, foot_pos[..., 0], foot_pos[..., 1])
        terms = rules.reward_terms(
            b,
            self.command,
            action=self.action,
            prev_action=self.prev_action,
            qd_prev=self.qd_prev,
            stand=self._stand,
            dt=self.dt,
            tau=tau,
            thigh_force=thigh_force,
            contact=contact,
            first_contact=first_contact,
            air_time=air_done,
            stride_len=stride_len,
            foot_height=foot_pos[..., 2] - FOOT_RADIUS - support,
            foot_speed=torch.linalg.vector_norm(foot_vel[..., :2], dim=-1),
        )
        self.qd_prev = b["qd"]
        fall = rules.is_fall(b["gravity"], base_force, self.base_weight)
        # weight · term · dt of every term, plus the termination penalty (paid once, not per second)
        r = torch.cat(
            [
                torch.stack([terms[k] for k in self._names[:-1]], dim=1) * self._wdt,
                (self.cfg.weights.termination * fall.to(self.dtype))[:, None],
            ],
            1,
        )
        reward = r.sum(dim=1)
        self._sums = self._sums + r
        outside = rules.outside_map(b["pos"], f.origin, f.extent)
        time_out, done = rules.episode_ends(fall, self.step_count, self.max_steps, outside)
        info: dict[str, Any] = {
            "time_out": time_out,
            "fall": fall,
            "contact": contact,
            "terms": terms,
            "base": b,
            "foot_pos": foot_pos,
        }
        # On the CPU simulator, where reading a tensor costs nothing, a step without episode ends skips
        # the resets (all-N draws and masked writes) and reuses the base frame; on Warp every step
        # runs the same kernels.
        any_done = not self.host_reads or bool(done.any())
        # Episode statistics of the finished envs, accumulated on the device.
        self._fell = fall
        if any_done:
            info["final_critic_obs"] = self._critic(b, self._proprio(b))
            donef = done.double()
            self._ep_acc += (self._sums.double() * donef[:, None]).sum(dim=0)
            self._ep_len += (self.step_count.double() * donef).sum() * self.dt
            self._ep_count += done.sum()
            self.reset_envs(done)
        resample = (self.step_count % self.resample_steps == 0) & ~done & (self.step_count > 0)
        if not self.host_reads or bool(resample.any()):
            self._sample_commands(resample)
        self.obs, self.critic_obs = self._observe(None if any_done else b)
        if not any_done:  # nothing was reset: the state the step reached is the current one
            info["final_critic_obs"] = self.critic_obs
        return self.obs, self.critic_obs, reward, done, info

    @property
    def episode_sums(self) -> dict[str, Tensor]:
        """Running sums of weight · term · dt of the current episodes, ``{term: (N,)}`` (views)."""
        return {k: self._sums[:, j] for j, k in enumerate(self._names)}

    def pop_episode_stats(self) -> dict[str, float]:
        """Means over the episodes finished since the last call (one host sync), then clear the accumulators.

        Returns:
            ``{term: mean episode sum}`` for every reward term and ``termination``, plus ``length_s``
            (mean episode length [s]); empty when no episode finished.
        """
        count = int(self._ep_count)
        out: dict[str, float] = {}
        if count:
            out = {k: v / count for k, v in zip(self._names, self._ep_acc.tolist(), strict=True)}
            out["length_s"] = float(self._ep_len) / count
        self._ep_acc.zero_()
        self._ep_len.zero_()
        self._ep_count.zero_()
        return out

    def close(self) -> None:
        self.sim.close()
