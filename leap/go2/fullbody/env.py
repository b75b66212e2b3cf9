"""The full-body navigation environment: :class:`FullBodyNavEnv`, a NavEnv whose body is the Go2 in MuJoCo.

Everything but the body is NavEnv's own code, run unchanged at 10 Hz: the action squash, the
per-episode scaling and EMA of the body command, the gimbal (per variant), the camera model and the
raycast on the tile heightmap, both belief maps, the observations, the reward, success and the time
budget. Only NavEnv's body hook (``_advance_body``) is replaced:

1. the smoothed twist u = (v, ψ̇) is clipped to π_loco's command range (v ∈ [−0.3, 1.5] m/s,
   |ψ̇| ≤ 1.5 rad/s, the ranges π_loco is trained on; they equal the navigation ranges of §6, so the
   clip only guards the contract);
2. π_loco runs ``round(dt · 50 Hz)`` = 5 steps at 50 Hz, each 4 MuJoCo physics steps of 5 ms
   (:data:`leap.go2.model.DECIMATION`), observing what it observes in :class:`leap.go2.env.LocoEnv`
   except that its actor height scan reads the fine belief map (:mod:`.observation`); the §12 fall
   (:func:`leap.go2.rules.fall_parts`: tilt > 60° or base–ground contact force > 25 % of the weight)
   is checked after every 50 Hz step;
3. the navigation pipeline then reads the body from MuJoCo's base pose (:func:`.body.body_from_base`).
   The camera, mounted as in NavEnv (0.3 m ahead of and 0.4 m above the body origin, in the body
   frame, §6), therefore sits rigidly on the trunk and follows its real roll, pitch and bobbing.

**Episode ends.** A fall is the §12 fall at any 50 Hz step, or the body centre entering the tile's
0.15 m border band (there is no terrain beyond the tile: NavEnv's "leaving the tile", reported as
``out_of_tile``). The §6 geometric fall (the centre entering F) is *not* a fall here: a Go2 that
steps into a pit falls only if it tips or lands on its base; otherwise it is stuck (φ = +inf there,
so it ends as a timeout). Success and timeout are NavEnv's.

**Batch.** All N rows play one tile, on one ``MjModel`` whose terrain is the tile's heightmap as a
MuJoCo height field (:class:`leap.go2.model.HeightField`, :func:`leap.go2.model.build_model`), stepped
together by :class:`leap.go2.sim.CpuSim`. Domain randomisation is off (nominal friction, mass and
motor strength).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap.constants import GRAVITY
from leap.go2.env import EnvConfig as LocoEnvConfig
from leap.go2.fullbody.body import (
    SPAWN_CLEARANCE,
    SPAWN_FOOTPRINT,
    base_from_body,
    body_from_base,
    level_spawn,
    square_offsets,
    standing_base_height,
)
from leap.go2.fullbody.observation import loco_proprio, scan_heights
from leap.go2.model import (
    DECIMATION,
    PUBLISHED_TOTAL_MASS,
    SENSOR_BASE_TOUCH,
    STAND_POSE,
    HeightField,
    build_model,
    stand_height,
)
from leap.go2.rules import fall_parts, quat_to_matrix
from leap.go2.scan import SCAN_CLIP, actor_pattern, scan_points
from leap.learn.env import NavEnv, TilePool
from leap.learn.env.config import EnvConfig, Variant
from leap.learn.env.dynamics import border_band, wrap_angle
from leap.learn.env.env import BodyAdvance


@dataclass(frozen=True, kw_only=True)
class LocoPolicy:
    """π_loco as the full-body environment runs it."""

    actor: torch.nn.Module
    """Deterministic actor: (B, 66) float32 observations → (B, 12) actions (``leap.go2.evaluate.load_policy``)."""
    action_scale: float = LocoEnvConfig.action_scale
    """Joint target = stand pose + action_scale · clip(action) [rad] (the policy file's value)."""
    action_clip: float = LocoEnvConfig.action_clip
    """|action| is clipped to this before scaling (LocoEnv's)."""
    source: str = ""
    """Where the actor came from (a path)."""

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> LocoPolicy:
        """A π_loco policy file (``leap-go2 train-loco``'s ``policy.pt``); None: the shipped one."""
        from leap.go2.evaluate import DEFAULT_POLICY, load_policy

        actor, meta = load_policy(path)
        return cls(
            actor=actor,
            action_scale=float(meta.get("action_scale", LocoEnvConfig.action_scale)),
            source=str(path if path is not None else DEFAULT_POLICY),
        )


class FullBodyNavEnv(NavEnv):
    """NavEnv with the Go2 in MuJoCo as its body (module docstring), all N rows on one tile.

    Args:
        cfg: Navigation environment configuration (the navigation policy's own; ``cfg.num_envs``
            Go2s).
        pool: Tile pool (its backend renders and keeps the belief maps).
        tile: The pool tile every row plays (one MjModel: one terrain).
        loco: π_loco.
        device: Torch device of the navigation tensors (MuJoCo and π_loco run on the CPU).
        seed: NavEnv's episode and sensor-noise seed.
        nthread: Threads of the MuJoCo rollout pool (0: the calling thread).
        scan_from_truth: π_loco's height scan reads the ground truth instead of the fine belief
            map; None: only for the GT variant (paper §Full-Body).
        base_height: h0 [m] of the body frame (module docstring); None:
            :func:`standing_base_height`.

    Attributes:
        sim: The :class:`~leap.go2.sim.CpuSim` of the N Go2s.
        field: The tile's heightmap as the MuJoCo terrain.
        spawn_xy: Spawn position of each row's current episode [m], (N, 2), float64.
        end_xy: Body position before the last step's in-place resets [m], (N, 2) tensor.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        pool: TilePool,
        *,
        tile: int,
        loco: LocoPolicy,
        device: str | torch.device = "cpu",
        seed: int = 0,
        nthread: int = 1,
        scan_from_truth: bool | None = None,
        base_height: float | None = None,
    ) -> None:
        from leap.go2.sim import CpuSim

        if not isinstance(pool, TilePool):
            raise TypeError(f"pool must be a TilePool, got {type(pool).__name__}")
        if not 0 <= int(tile) < pool.num_tiles:
            raise ValueError(f"tile must lie in [0, {pool.num_tiles}), got {tile}")
        if not isinstance(loco, LocoPolicy):
            raise TypeError(f"loco must be a LocoPolicy, got {type(loco).__name__}")
        steps = cfg.dt * C.LOCO_CONTROL_HZ
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(f"cfg.dt must be a whole number of 50 Hz π_loco steps, got {cfg.dt} s")
        pinned = torch.full((cfg.num_envs,), int(tile), dtype=torch.int64)
        self._spawn_cache: dict[tuple[float, ...], np.ndarray] = {}  # chain point → level spawn
        self.field = HeightField(
            heights=pool.heights[int(tile)].cpu().numpy().astype(np.float64), resolution=pool.resolution
        )
        super().__init__(cfg, pool, device=device, seed=seed, tile_assignment=pinned.to(device))
        self.loco = loco
        self.loco_steps = round(steps)
        self.scan_from_truth = cfg.variant is Variant.GT if scan_from_truth is None else bool(scan_from_truth)
        self.model = build_model(self.field)
        self.sim = CpuSim(self.model, self.num_envs, nthread=nthread)
        # The last step's fall conditions per env: tilted, base contact, diverged, out of tile (fall_cause).
        self._fall_flags = np.zeros((4, self.num_envs), bool)
        self.base_height = standing_base_height() if base_height is None else float(base_height)
        if not 0.0 < self.base_height < 1.0:
            raise ValueError(f"base_height must lie in (0, 1) m, got {self.base_height}")
        self.nominal_height = stand_height()
        self.weight = PUBLISHED_TOTAL_MASS * GRAVITY
        self.joint_lo = self.model.jnt_range[1:, 0].copy()
        self.joint_hi = self.model.jnt_range[1:, 1].copy()
        self.loco_action = np.zeros((self.num_envs, 12))
        self.spawn_xy = np.zeros((self.num_envs, 2))
        self.end_xy = self.xy.clone()

    def close(self) -> None:
        """Stop the MuJoCo thread pool."""
        self.sim.close()

    def step(self, actions: torch.Tensor):
        """NavEnv's step (same arguments and returns); also sets :attr:`end_xy`."""
        out = super().step(actions)
        self.end_xy = out[4]["final_xy"]
        return out

    # -- body pose ------------------------------------------------------------------------------------
    def body_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The navigation body pose of every Go2 now: ``body_from_base`` of the MuJoCo base pose."""
        qpos = self.sim.qpos
        return body_from_base(qpos[:, :3], quat_to_matrix(qpos[:, 3:7]), self.base_height)

    def _spawn_points(self, tile: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """NavEnv's chain points moved onto level ground for the Go2's footprint (:func:`level_spawn`),
        among feasible cells of finite φ; the rows outside ``idx`` keep the chain point."""
        xy = super()._spawn_points(tile, idx)
        if idx.numel() == 0:
            return xy
        t = torch.full((1,), int(tile[idx[0]]), dtype=torch.int64, device=tile.device)  # one pinned tile

        def allowed(cand: np.ndarray) -> np.ndarray:
            c = torch.as_tensor(cand, dtype=torch.float32, device=xy.device)
            tt = t.expand(len(cand))
            return (self.pool.feasible_at(tt, c) & torch.isfinite(self.pool.phi_at(tt, c))).cpu().numpy()

        rows = xy[idx].double().cpu().numpy()
        moved = np.empty_like(rows)
        for i, p in enumerate(rows):  # one tile and difficulty: few distinct chain points, searched once
            key = tuple(p.round(6))
            if key not in self._spawn_cache:
                self._spawn_cache[key] = level_spawn(self.field, p[None], allowed=allowed)[0]
            moved[i] = self._spawn_cache[key]
        return xy.index_put((idx,), torch.as_tensor(moved, dtype=xy.dtype, device=xy.device))

    def _start_episodes(self, mask: torch.Tensor, idx: torch.Tensor) -> None:
        """NavEnv's new episodes (spawn, randomisation, first image), then the Go2s of ``idx`` are
        placed level at the spawn, facing ψ0, standing in the stand pose with their lowest foot
        :data:`SPAWN_CLEARANCE` above the highest cell within ±0.3 m, at rest."""
        super()._start_episodes(mask, idx)
        rows = idx.cpu().numpy().astype(np.intp)
        if rows.size == 0:
            return
        xy = self.xy[idx].double().cpu().numpy()
        yaw = self.yaw[idx].double().cpu().numpy()
        foot = square_offsets(SPAWN_FOOTPRINT, self.field.resolution)
        ground = self.field.height_at(xy[:, :1] + foot[:, 0], xy[:, 1:] + foot[:, 1]).max(axis=1)
        qpos = np.zeros((rows.size, self.model.nq))
        qpos[:, :7] = base_from_body(xy, yaw, ground, self.nominal_height + SPAWN_CLEARANCE)
        qpos[:, 7:] = STAND_POSE
        self.sim.set_state(rows, qpos, np.zeros((rows.size, self.model.nv)))
        self.loco_action[rows] = 0.0
        self.spawn_xy[rows] = xy

    # -- π_loco ------------------------------------------------------------------------------------------
    def loco_observation(
        self, command: np.ndarray, belief: tuple[np.ndarray, np.ndarray], foot_z: np.ndarray
    ) -> np.ndarray:
        """π_loco's actor observation now: :func:`loco_proprio` and the belief-sampled scan.

        Args:
            command: Twist command (v, ψ̇), shape (N, 2).
            belief: The fine belief (stats (N, 5, L, L), origin (N, 2)) as NumPy.
            foot_z: Foot level [m] for scans with nothing known, shape (N,).

        Returns:
            Shape (N, 66), float32: proprioception (47) then the actor scan (19) =
            clip(h − (z_base − z_nominal), ±1 m), as in LocoEnv.
        """
        qpos, qvel = self.sim.qpos, self.sim.qvel
        rot = quat_to_matrix(qpos[:, 3:7])
        yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
        pts = scan_points(qpos[:, :2], yaw, actor_pattern(command))
        h = scan_heights(
            belief[0],
            belief[1],
            pts,
            truth=self.field,
            spawn_xy=self.spawn_xy,
            foot_z=foot_z,
            all_truth=self.scan_from_truth,
        )
        rel = np.clip(h - (qpos[:, 2:3] - self.nominal_height), -SCAN_CLIP, SCAN_CLIP)
        return np.concatenate([loco_proprio(qpos, qvel, self.loco_action, command), rel], axis=1).astype(
            np.float32
        )

    def fall_cause_at(self, j: int) -> str | None:
        """Why env ``j`` fell in the last step (:func:`fall_cause`; None: it did not)."""
        return fall_cause(*(bool(x) for x in self._fall_flags[:, j]))

    @property
    def fall_cause(self) -> list[str | None]:
        """Per env, why it fell in the last step (:meth:`fall_cause_at`)."""
        return [self.fall_cause_at(j) for j in range(self.num_envs)]

    def _advance_body(self, u: torch.Tensor) -> BodyAdvance:
        """The Go2 body: 5 π_loco steps at 50 Hz tracking the clipped twist ``u`` (N, 2), the §12
        fall after each, then the body pose from MuJoCo (module docstring)."""
        cmd = u.detach().double().cpu().numpy()
        cmd = np.stack(
            [cmd[:, 0].clip(C.V_MIN, C.V_MAX), cmd[:, 1].clip(-C.YAW_RATE_MAX, C.YAW_RATE_MAX)], axis=1
        )
        fine = self.beliefs["fine"]
        belief = (_numpy(fine.stats), _numpy(fine.origin))
        foot_z = self.z.double().cpu().numpy()
        tilted = np.zeros(self.num_envs, bool)
        contact = np.zeros(self.num_envs, bool)
        for _ in range(self.loco_steps):
            obs = self.loco_observation(cmd, belief, foot_z)
            with torch.no_grad():
                action = self.loco.actor(torch.from_numpy(obs)).double().numpy()
            self.loco_action = np.clip(action, -self.loco.action_clip, self.loco.action_clip)
            target = np.clip(
                STAND_POSE + self.loco.action_scale * self.loco_action, self.joint_lo, self.joint_hi
            )
            sd = self.sim.step(target, DECIMATION)
            gravity = -quat_to_matrix(self.sim.qpos[:, 3:7])[:, 2, :]
            t, c = fall_parts(gravity, sd[:, :, SENSOR_BASE_TOUCH].max(axis=1)[:, 0], self.weight)
            tilted |= t
            contact |= c
        xyz, yaw, rot = self.body_pose()
        finite = np.isfinite(xyz).all(axis=1) & np.isfinite(rot).all(axis=(1, 2))
        fell = tilted | contact | ~finite  # a diverged simulation counts as a fall (never seen; a guard)
        last = torch.cat([self.xy, self.z[:, None]], dim=1).double().cpu().numpy()
        xyz = np.where(finite[:, None], xyz, last)
        rot = np.where(finite[:, None, None], rot, self.rot.double().cpu().numpy())
        yaw = np.where(finite, yaw, self.yaw.double().cpu().numpy())
        f32 = dict(dtype=torch.float32, device=self.device)
        xy_t = torch.as_tensor(xyz[:, :2], **f32)
        yaw_t = torch.as_tensor(yaw, **f32)
        # Speed along the mid-step heading and the yaw rate produced (robot state, §9).
        mid = self.yaw + 0.5 * wrap_angle(yaw_t - self.yaw)
        delta = xy_t - self.xy
        speed = (delta[:, 0] * torch.cos(mid) + delta[:, 1] * torch.sin(mid)) / self.cfg.dt
        out_of_tile = border_band(self.pool, xy_t)
        self._fall_flags = np.stack([tilted, contact, ~finite, out_of_tile.cpu().numpy()])
        return BodyAdvance(
            xy=xy_t,
            yaw=wrap_angle(yaw_t),
            z=torch.as_tensor(xyz[:, 2], **f32),
            rot=torch.as_tensor(rot, **f32),
            fall=torch.as_tensor(fell, device=self.device) | out_of_tile,
            out_of_tile=out_of_tile,
            speed=speed,
            yaw_rate=wrap_angle(yaw_t - self.yaw) / self.cfg.dt,
        )


def fall_cause(tilted: bool, base_contact: bool, diverged: bool, out_of_tile: bool) -> str | None:
    """Why a full-body episode fell this step: ``"tilt"`` (> 60°), ``"base_contact"`` (trunk/head
    force > 25 % of m·g), both joined by ``+`` when both happened within the step's π_loco steps,
    ``"out_of_tile"``, ``"diverged"`` (non-finite MuJoCo state); None when it did not fall."""
    parts = [name for name, on in (("tilt", tilted), ("base_contact", base_contact)) if on]
    if diverged:
        parts.append("diverged")
    if out_of_tile and not parts:
        parts.append("out_of_tile")
    return "+".join(parts) or None


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
