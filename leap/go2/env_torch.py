"""The π_loco training environment, device-resident: torch tensors on the simulator's device (§12, §13).

:class:`TorchLocoEnv` is :class:`leap.go2.env.LocoEnv` — the same observations (actor 66, critic 190),
reward terms and weights, fall (§12) / time-out / out-of-map logic, curriculum, spawns, command
sampling and resampling, domain randomisation and gait memory — with every array a float32 (or
bool/int64) torch tensor on the device of a :class:`leap.go2.sim.WarpSim`, which it drives through
:meth:`~leap.go2.sim.WarpSim.step_torch` and the masked writes
:meth:`~leap.go2.sim.WarpSim.set_state_where` / :meth:`~leap.go2.sim.WarpSim.set_params_where`.

No host synchronisation in :meth:`TorchLocoEnv.step`: control flow never depends on tensor values.
Resets are ``torch.where`` writes over all environments (``reset_envs`` takes a bool mask (N,);
every random draw is made for all N envs and used where the mask is set), random numbers come from
a ``torch.Generator`` on the device seeded from ``config.seed``, buffer overflows accumulate on the
device (``sim.check_overflow()``, once per PPO iteration) and episode statistics of finished envs
accumulate on the device (:meth:`TorchLocoEnv.pop_episode_stats`, once per iteration). The reward
terms are the very functions of :mod:`leap.go2.rewards` (one body for NumPy and torch); scans and
heightmap lookups use the torch twins in :mod:`leap.go2.scan` / :mod:`leap.go2.model`.

Random streams differ from LocoEnv's (torch vs NumPy generators), so the two agree step for step
only where nothing is random (fixed command and spawn, collapsed randomisation ranges: tested).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from leap import constants as C
from leap.go2 import rewards as R
from leap.go2 import scan
from leap.go2.env import (
    BACKWARD_SPAN,
    CONTACT_THRESHOLD,
    GRAVITY,
    EnvConfig,
    advance_command_odometry,
    command_kinds,
    curriculum_moves,
    env_kinds,
    is_fall,
    quat_to_matrix,
)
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
from leap.go2.terrain import KINDS, LocoTerrain, make_terrain


class TorchLocoEnv:
    """Vectorised π_loco environment on a MuJoCo Warp simulator, all state as device tensors.

    Args:
        config: Settings; ``config.device`` must name a Warp simulator ('warp', 'warp:cuda:0',
            'warp:cpu').
        terrain: The map; None → ``make_terrain(config.terrain)``.
        fixed_command: If given, (v [m/s], ψ̇ [rad/s]) held for every env; else sampled (§13 ranges).
        spawn: If given, (x [m], y [m], yaw [rad]) of every spawn; else patch centres of the curriculum.

    Attributes:
        obs: Actor observations, (N, 66) float32 (layout: :mod:`leap.go2.env`).
        critic_obs: Critic observations, (N, 190) float32.
        device: The torch device of every tensor (the simulator's).
        generator: The ``torch.Generator`` of all random draws (on ``device``).
        level, kind: Curriculum row and terrain column of every env, (N,) int64.
        command: Twist commands (v, ψ̇), (N, 2) float32.
        step_count: Control steps since each env's reset, (N,) int64.

    Raises:
        ValueError: ``config.device`` is 'cpu' (use :class:`leap.go2.env.LocoEnv`).
    """

    def __init__(
        self,
        config: EnvConfig,
        *,
        terrain: LocoTerrain | HeightField | None = None,
        fixed_command: tuple[float, float] | None = None,
        spawn: tuple[float, float, float] | None = None,
    ) -> None:
        if not config.device.startswith("warp"):
            raise ValueError(
                f"TorchLocoEnv needs a MuJoCo Warp simulator: config.device must be 'warp' or "
                f"'warp:<device>', got {config.device!r} (use LocoEnv for the CPU simulator)"
            )
        from leap.go2.sim import WarpSim

        self.cfg = config
        if terrain is None:
            terrain = make_terrain(config.terrain)
        self.loco_terrain = terrain if isinstance(terrain, LocoTerrain) else None
        self.field: HeightField = terrain.field if isinstance(terrain, LocoTerrain) else terrain
        self.model = build_model(self.field)
        self.nominal_height = stand_height()
        self.sim = WarpSim(self.model, config.num_envs, device=config.warp_device)
        self.device = dev = self.sim.torch_device
        self.generator = torch.Generator(device=dev)
        self.generator.manual_seed(config.seed)
        self.dt = PHYSICS_DT * DECIMATION
        self.max_steps = round(config.episode_s / self.dt)
        self.resample_steps = max(1, round(config.command_resample_s / self.dt))
        self.fixed_command = fixed_command
        self.spawn = spawn
        n = config.num_envs

        def f32(x: Any) -> Tensor:
            return torch.as_tensor(np.asarray(x, np.float64), dtype=torch.float32, device=dev)

        self._heights = f32(self.field.heights)
        self._support = f32(support_field(self.field, R.CLEARANCE_SUPPORT_RADIUS).heights)
        self._stand = f32(STAND_POSE)
        self._joint_lo = f32(self.model.jnt_range[1:, 0])
        self._joint_hi = f32(self.model.jnt_range[1:, 1])
        self._critic_pattern = f32(scan.critic_pattern())
        # Constants of the spawns and commands, uploaded once (no host→device copy inside step).
        self._fixed_command = None if fixed_command is None else f32(fixed_command).expand(n, 2)
        self._spawn_xy = None if spawn is None else f32(spawn[:2]).expand(n, 2)
        self._spawn_yaw = None if spawn is None else f32(spawn[2]).expand(n)
        self.base_weight = torch.full((n,), PUBLISHED_TOTAL_MASS * GRAVITY, dtype=torch.float32, device=dev)
        self.action = torch.zeros((n, 12), device=dev)
        self.prev_action = torch.zeros((n, 12), device=dev)
        self.command = torch.zeros((n, 2), device=dev)
        self.step_count = torch.zeros(n, dtype=torch.int64, device=dev)
        self.air_time = torch.zeros((n, 4), device=dev)
        self.contact = torch.ones((n, 4), dtype=torch.bool, device=dev)
        self.liftoff_xy = torch.zeros((n, 4, 2), device=dev)
        self.qd_prev = torch.zeros((n, 12), device=dev)
        self.level = self._randint(0, config.max_init_level + 1, (n,))
        if config.fixed_kinds:
            self.kind = torch.as_tensor(env_kinds(n), device=dev)
        else:
            self.kind = self._randint(0, len(KINDS), (n,))
        self.spawn_xy = torch.zeros((n, 2), device=dev)
        self.command_odom = torch.zeros((n, 3), device=dev)
        self._fell = torch.zeros(n, dtype=torch.bool, device=dev)
        self.params = torch.zeros((n, 3), device=dev)  # friction, mass offset, motor strength
        # Per-term weights · dt as one vector (the terms in RewardWeights order; termination last, per step).
        self._names = (*(k for k in config.weights.names() if k != "termination"), "termination")
        self._wdt = f32([getattr(config.weights, k) * self.dt for k in self._names[:-1]])
        self._sums = torch.zeros((n, len(self._names)), device=dev)  # running episode sums, (N, terms)
        self._ep_acc = torch.zeros(len(self._names), dtype=torch.float64, device=dev)
        self._ep_len = torch.zeros((), dtype=torch.float64, device=dev)
        self._ep_count = torch.zeros((), dtype=torch.int64, device=dev)
        self.reset_envs(torch.ones(n, dtype=torch.bool, device=dev))
        self.sim.step_torch(self._stand.expand(n, 12).contiguous(), 1)
        self.obs, self.critic_obs = self._observe()

    # -- random draws (all on the device generator) -------------------------------------------------
    def _uniform(self, lo: float, hi: float, shape: tuple[int, ...]) -> Tensor:
        u = torch.rand(shape, generator=self.generator, device=self.device)
        return lo + (hi - lo) * u

    def _randint(self, lo: int, hi: int, shape: tuple[int, ...]) -> Tensor:
        return torch.randint(lo, hi, shape, generator=self.generator, device=self.device)

    # -- episode management -------------------------------------------------------------------
    def _sample_commands(self, mask: Tensor) -> None:
        """New commands where ``mask`` (N,) bool: v ~ U[V_MIN, V_MAX], ψ̇ ~ U[±YAW_RATE_MAX]; zero w.p.
        still_fraction, v = 0 w.p. turn_fraction, v ~ U[V_MIN, V_MIN/2] w.p. backward_fraction (LocoEnv's
        rule)."""
        n = self.cfg.num_envs
        if self._fixed_command is not None:
            new = self._fixed_command
        else:
            v = self._uniform(C.V_MIN, C.V_MAX, (n,))
            w = self._uniform(-C.YAW_RATE_MAX, C.YAW_RATE_MAX, (n,))
            u = torch.rand(n, generator=self.generator, device=self.device)
            still, turn, back = command_kinds(u, self.cfg)
            v = torch.where(back, C.V_MIN + (v - C.V_MIN) * BACKWARD_SPAN, v)
            new = torch.stack([v.masked_fill(still | turn, 0.0), w.masked_fill(still, 0.0)], dim=-1)
        self.command = torch.where(mask[:, None], new, self.command)

    def _patch_centre(self, level: Tensor, kind: Tensor) -> Tensor:
        """Torch :meth:`LocoTerrain.patch_centre`: world xy [m] (N, 2) of patch (level, kind)."""
        p = self.loco_terrain.config.patch
        return torch.stack([(kind + 0.5) * p, (level + 0.5) * p], dim=-1).float()

    def _update_curriculum(self, mask: Tensor) -> None:
        if self.loco_terrain is None or not self.cfg.curriculum:
            return
        walked = torch.linalg.vector_norm(self.sim.torch["qpos"][:, :2] - self.spawn_xy, dim=1)
        commanded = torch.linalg.vector_norm(self.command_odom[:, :2], dim=1)
        up, down = curriculum_moves(walked, commanded, self._fell, self.loco_terrain.config.patch)
        levels = self.loco_terrain.config.levels
        lv = self.level + up.long() - down.long()
        lv = torch.where(lv >= levels, self._randint(0, levels, lv.shape), lv)  # solved the top: anywhere
        self.level = torch.where(mask, lv.clamp(0, levels - 1), self.level)

    def reset_envs(self, mask: Tensor) -> None:
        """Respawn the environments where ``mask`` (N,) bool is set: pose, commands, randomisation, gait memory.

        Masked writes over all N envs; the other envs' state (and their simulator worlds) are untouched.
        """
        n, dev = self.cfg.num_envs, self.device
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
            xy = centre + self._uniform(-0.2, 0.2, (n, 2))
            yaw = self._uniform(-math.pi, math.pi, (n,))
            planks = self.kind == KINDS.index("planks")
            plank_yaw = self._randint(0, 4, (n,)) * (0.5 * math.pi) + self._uniform(-0.2, 0.2, (n,))
            yaw = torch.where(planks, plank_yaw, yaw)
            xy = torch.where(planks[:, None], centre, xy)
        else:
            xy, yaw = torch.zeros((n, 2), device=dev), torch.zeros(n, device=dev)
        ground = height_at_torch(self._heights, self.field.resolution, self.field.origin, xy[:, 0], xy[:, 1])
        qpos = torch.cat(
            [
                xy,
                (ground + self.nominal_height + 0.02)[:, None],
                torch.cos(0.5 * yaw)[:, None],
                torch.zeros((n, 2), device=dev),
                torch.sin(0.5 * yaw)[:, None],
                self._stand.expand(n, 12),
            ],
            dim=1,
        )
        self.sim.set_state_where(mask, qpos, torch.zeros((n, 18), device=dev))
        fr = self._uniform(*self.cfg.friction_range, (n,))
        mo = self._uniform(*self.cfg.mass_offset_range, (n,))
        ms = self._uniform(*self.cfg.motor_strength_range, (n,))
        self.sim.set_params_where(mask, friction=fr, mass_offset=mo, motor_strength=ms)
        m1, m2 = mask[:, None], mask[:, None, None]
        self.params = torch.where(m1, torch.stack([fr, mo, ms], dim=-1), self.params)
        self.base_weight = torch.where(mask, (PUBLISHED_TOTAL_MASS + mo) * GRAVITY, self.base_weight)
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
        """Base kinematics (copies, float32): pos (N, 3), rot (N, 3, 3), v_body, v_world, omega, gravity (N, 3), yaw (N,), q, qd (N, 12)."""
        qpos, qvel = self.sim.torch["qpos"].clone(), self.sim.torch["qvel"].clone()
        rot = quat_to_matrix(qpos[:, 3:7])
        v_body = torch.einsum("nji,nj->ni", rot, qvel[:, 0:3])
        return {
            "pos": qpos[:, 0:3],
            "rot": rot,
            "v_body": v_body,
            "v_world": qvel[:, 0:3],
            "omega": qvel[:, 3:6],
            "gravity": -rot[:, 2, :],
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

    def _observe(self) -> tuple[Tensor, Tensor]:
        b = self.base_frame()
        proprio = torch.cat(
            [b["v_body"], b["omega"], b["gravity"], b["q"] - self._stand, b["qd"], self.action, self.command],
            dim=1,
        )
        actor = torch.cat([proprio, self._scan(b, scan.actor_pattern_torch(self.command))], dim=1)
        critic = torch.cat(
            [proprio, self._scan(b, self._critic_pattern), self.params, self.contact.float()], dim=1
        )
        return actor, critic

    # -- step ---------------------------------------------------------------------------------------
    def step(self, action: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]:
        """Apply joint-position actions for one 20 ms control step, without a host synchronisation.

        Args:
            action: (N, 12) tensor on :attr:`device`; target = stand pose + action_scale · clip(action)
                [rad]. Not checked for finiteness (that would synchronise).

        Returns:
            ``(obs (N, 66), critic_obs (N, 190), reward (N,), done (N,) bool, info)``; info holds
            ``time_out``, ``fall``, ``contact`` (N, 4) bool, ``terms`` (per-term values (N,)), ``base``
            (:meth:`base_frame` after the physics, before resets), ``foot_pos`` (N, 4, 3). Finished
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
        action = action.to(self.device, torch.float32)
        self.prev_action = self.action
        self.action = action.clamp(-self.cfg.action_clip, self.cfg.action_clip)
        target = torch.clamp(
            self._stand + self.cfg.action_scale * self.action, self._joint_lo, self._joint_hi
        )
        sd = self.sim.step_torch(target.contiguous(), DECIMATION)  # (nstep, N, 45), a reused buffer
        self.step_count = self.step_count + 1
        self.command_odom = advance_command_odometry(self.command_odom, self.command, self.dt)
        b = self.base_frame()
        foot_force = sd[:, :, SENSOR_FOOT_TOUCH].amax(dim=0)
        base_force = sd[:, :, SENSOR_BASE_TOUCH].amax(dim=0)[:, 0]
        thigh_force = sd[:, :, SENSOR_THIGH_TOUCH].amax(dim=0)
        foot_pos = sd[-1, :, SENSOR_FOOT_POS].reshape(n, 4, 3).clone()
        foot_vel = sd[-1, :, SENSOR_FOOT_VEL].reshape(n, 4, 3).clone()
        tau = sd[-1, :, SENSOR_TORQUE].clone()
        contact = foot_force > CONTACT_THRESHOLD
        # Gait memory: air time and stride of the swing that ends now.
        first_contact = contact & (self.air_time > 0)
        liftoff = ~contact & self.contact
        self.liftoff_xy = torch.where(liftoff[..., None], foot_pos[..., :2], self.liftoff_xy)
        self.air_time = self.air_time + self.dt * (~contact).float()
        air_done = self.air_time
        sign = torch.where(self.command[:, :1] < 0, -1.0, 1.0)
        heading = torch.stack([torch.cos(b["yaw"]), torch.sin(b["yaw"])], dim=-1) * sign
        stride_len = torch.einsum("nkc,nc->nk", foot_pos[:, :, :2] - self.liftoff_xy, heading)
        self.air_time = self.air_time.masked_fill(contact, 0.0)
        self.contact = contact
        f = self.field
        support = height_at_torch(self._support, f.resolution, f.origin, foot_pos[..., 0], foot_pos[..., 1])
        foot_h = foot_pos[..., 2] - FOOT_RADIUS - support
        w = self.cfg.weights
        yaw_rate = (b["rot"] @ b["omega"][:, :, None])[:, 2, 0]  # world z component
        c, s = torch.cos(b["yaw"]), torch.sin(b["yaw"])
        vw = b["v_world"]
        v_yaw = torch.stack([c * vw[:, 0] + s * vw[:, 1], -s * vw[:, 0] + c * vw[:, 1]], dim=-1)
        terms = {
            "track_lin_vel": R.track_lin_vel(v_yaw, self.command),
            "track_ang_vel": R.track_ang_vel(yaw_rate, self.command),
            "lin_vel_z": R.lin_vel_z(vw[:, 2]),
            "ang_vel_xy": R.ang_vel_xy(b["omega"]),
            "torques": R.torques(tau),
            "joint_acc": R.joint_acc(b["qd"], self.qd_prev, self.dt),
            "action_rate": R.action_rate(self.action, self.prev_action),
            "orientation": R.orientation(b["gravity"]),
            "undesired_contacts": R.undesired_contacts(thigh_force),
            "feet_air_time": R.feet_air_time(first_contact, air_done, self.command),
            "foot_clearance": R.foot_clearance(foot_h, torch.linalg.vector_norm(foot_vel[..., :2], dim=-1)),
            "stride": R.stride(first_contact, stride_len, self.command),
            "trot": R.trot(contact, self.command),
            "stand_still": R.stand_still(b["q"], self._stand, self.command),
        }
        self.qd_prev = b["qd"]
        fall = is_fall(b["gravity"], base_force, self.base_weight)
        # weight · term · dt of every term, plus the termination penalty (paid once, not per second)
        r = torch.cat(
            [
                torch.stack([terms[k] for k in self._names[:-1]], dim=1) * self._wdt,
                (w.termination * fall.float())[:, None],
            ],
            1,
        )
        reward = r.sum(dim=1)
        self._sums = self._sums + r
        ext, (ox, oy), pos = f.extent, f.origin, b["pos"]
        outside = (
            (pos[:, 0] < ox + 0.5)
            | (pos[:, 0] > ox + ext[0] - 0.5)
            | (pos[:, 1] < oy + 0.5)
            | (pos[:, 1] > oy + ext[1] - 0.5)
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
        # Episode statistics of the finished envs, accumulated on the device.
        donef = done.double()
        self._ep_acc += (self._sums.double() * donef[:, None]).sum(dim=0)
        self._ep_len += (self.step_count.double() * donef).sum() * self.dt
        self._ep_count += done.sum()
        self._fell = fall
        self.reset_envs(done)
        resample = (self.step_count % self.resample_steps == 0) & ~done & (self.step_count > 0)
        self._sample_commands(resample)
        self.obs, self.critic_obs = self._observe()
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
