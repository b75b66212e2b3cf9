"""Full-body navigation: the navigation policy, unchanged, steering the Go2 in MuJoCo (§12 "Full body",
paper Table II).

:class:`FullBodyNavEnv` is a :class:`~leap.learn.env.NavEnv` whose body model is the Go2 instead of
the §6 kinematic unicycle. Everything else is NavEnv's own code, run unchanged at 10 Hz: the action
squash, the per-episode scaling and EMA of the body command, the gimbal (per variant), the camera
model and the raycast on the tile heightmap, both belief maps, the observations, the reward, success
and the time budget. Only :meth:`NavEnv._advance_body` is replaced:

1. the smoothed twist u = (v, ψ̇) is clipped to π_loco's command range (v ∈ [−0.3, 1.5] m/s,
   |ψ̇| ≤ 1.5 rad/s, the ranges π_loco is trained on, ``leap.go2.env``; they equal the navigation
   ranges of §6, so the clip only guards the contract);
2. π_loco runs ``round(dt · 50 Hz)`` = 5 steps at 50 Hz, each 4 MuJoCo physics steps of 5 ms
   (:data:`leap.go2.model.DECIMATION`), observing exactly what it observes in
   :class:`~leap.go2.env.LocoEnv` except that its 19-point actor height scan reads the **fine belief
   map** (:func:`scan_heights`); the §12 fall (:func:`~leap.go2.env.is_fall`: tilt > 60° or
   base–ground contact force > 25 % of the weight) is checked after every 50 Hz step;
3. the navigation pipeline then reads the body from MuJoCo's base pose (:func:`body_from_base`).

**Body frame.** The navigation body frame is the Go2's base (trunk) frame moved down its own z axis
by the standing base height h0 (:func:`standing_base_height`, ≈ 0.29 m): origin
b = p_base − h0 · R_base e_z, rotation R_base. So (xy, z) = b is the foot level under the trunk of a
robot standing at its nominal height (on level ground exactly the terrain height, as NavEnv's
z_t = h at the centre cell), yaw = atan2(R₁₀, R₀₀), and the attitude is the real one. The camera,
mounted as in NavEnv (0.3 m ahead of and 0.4 m above b, in the body frame, §6), therefore sits rigidly
on the trunk at p_base + R_base · (0.3, 0, 0.4 − h0) and follows its real roll, pitch and bobbing.

**Episode ends.** A fall is the §12 fall at any 50 Hz step, or the body centre entering the tile's
0.15 m border band (there is no terrain beyond the tile: NavEnv's "leaving the tile", reported as
``out_of_tile``). The §6 geometric fall (the centre entering F) is *not* a fall here: a Go2 that
steps into a pit falls only if it tips or lands on its base; otherwise it is stuck (φ = +inf there,
so it ends as a timeout). Success and timeout are NavEnv's.

**Batch.** One batch = one layout: the N episodes of a held-out tile (6 in the protocol) run as N
environments pinned to that tile, on one ``MjModel`` whose terrain is the tile's heightmap as a MuJoCo
height field (:class:`~leap.go2.model.HeightField`, :func:`~leap.go2.model.build_model`), stepped
together by :class:`~leap.go2.sim.CpuSim`. Domain randomisation is off (nominal friction, mass and
motor strength).
"""

from __future__ import annotations

import functools
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap.go2.env import EnvConfig as LocoEnvConfig
from leap.go2.model import (
    DECIMATION,
    PUBLISHED_TOTAL_MASS,
    SENSOR_BASE_TOUCH,
    STAND_POSE,
    HeightField,
    build_model,
    stand_height,
)
from leap.go2.rules import GRAVITY, fall_parts, quat_to_matrix
from leap.go2.scan import SCAN_CLIP, actor_pattern, scan_points
from leap.learn.env import NavEnv, TilePool
from leap.learn.env.config import EnvConfig, Variant
from leap.learn.env.dynamics import border_band, wrap_angle
from leap.learn.env.env import BodyAdvance
from leap.learn.evaluate.episodes import outcome_record
from leap.learn.evaluate.protocol import check_families
from leap.learn.evaluate.report import json_safe, mean_std, row_label, runs_json

__all__ = [
    "OBSERVED_MIN_COUNT",
    "FullBodyEvalConfig",
    "FullBodyNavEnv",
    "LocoPolicy",
    "base_from_body",
    "body_from_base",
    "evaluate_fullbody",
    "fill_scan",
    "level_spawn",
    "loco_proprio",
    "markdown_table",
    "observed_heights",
    "run_layout",
    "scan_heights",
    "standing_base_height",
    "summarize_fullbody",
    "write_outputs",
]

OBSERVED_MIN_COUNT = 1e-3
"""A fine-belief cell is *observed* when its decayed point weight n is at least this (§8 stats).
Decay scales n and S1 alike, so S1/n stays the mean observed height however old the evidence; 1e−3 is
one point seen ≈ 95 control steps (9.5 s) ago at α_f = 0.93, or a diffusion spill (λ = 0.01) of 0.1
points from a neighbour. Below it the cell counts as unobserved (exactly 0 in a never-seen cell)."""
SPAWN_CLEARANCE = 0.02
"""The Go2 is spawned with its lowest foot this far above the highest terrain under it [m]
(LocoEnv's respawn clearance)."""
SPAWN_FOOTPRINT = 0.3
"""Half-side [m] of the square around the spawn whose highest cell sets the spawn height (the feet
lie within ±0.2 m × ±0.15 m of the base)."""
SPAWN_LEVEL_TOLERANCE = 0.05
"""A spawn is *level* when the terrain under its footprint square spans at most this [m]."""
SPAWN_SEARCH_RADIUS = 1.0
"""How far [m] :func:`level_spawn` may move a spawn to find level ground."""


# -- the Go2 as the navigation body -----------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def standing_base_height() -> float:
    """Base height h0 [m] above the feet of the Go2 standing still under its stand-pose servos.

    Measured once per process: the ``stand`` keyframe on a ground plane, the servos holding
    :data:`STAND_POSE`, base height averaged over t ∈ [1, 2] s (it sinks from the keyframe's
    :func:`stand_height` ≈ 0.335 m to ≈ 0.29 m). The navigation body frame is the base frame moved
    down by h0 (module docstring), so the camera is 0.4 m above the feet of a standing robot, as in
    the navigation training environment.
    """
    import mujoco

    m = build_model()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = STAND_POSE
    steps = round(1.0 / m.opt.timestep)
    heights = []
    for k in range(2 * steps):
        mujoco.mj_step(m, d)
        if k >= steps:
            heights.append(float(d.qpos[2]))
    return float(np.mean(heights))


def body_from_base(
    pos: np.ndarray, rot: np.ndarray, base_height: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The navigation body pose of a Go2 base pose (module docstring, "Body frame").

    Args:
        pos: Base (trunk) position in the world [m], shape (N, 3).
        rot: Base-to-world rotation, shape (N, 3, 3) (columns = base x, y, z axes).
        base_height: h0 [m], the body origin's distance below the base along the base z axis.

    Returns:
        ``(xyz, yaw, rot)``: body origin b = pos − h0 · R e_z, shape (N, 3) [m] (x, y, foot level z);
        heading atan2(R₁₀, R₀₀) [rad], shape (N,), in [−π, π]; the rotation, unchanged, (N, 3, 3).
    """
    pos = np.asarray(pos, np.float64)
    rot = np.asarray(rot, np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos must have shape (N, 3), got {pos.shape}")
    if rot.shape != (pos.shape[0], 3, 3):
        raise ValueError(f"rot must have shape ({pos.shape[0]}, 3, 3), got {rot.shape}")
    xyz = pos - base_height * rot[:, :, 2]
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    return xyz, yaw, rot


def base_from_body(xy: np.ndarray, yaw: np.ndarray, ground: np.ndarray, height: float) -> np.ndarray:
    """A level Go2 free-joint pose (qpos[:7]) above a body position: for spawning.

    Args:
        xy: Body position [m], shape (N, 2).
        yaw: Heading [rad], shape (N,).
        ground: Terrain height to stand on [m], shape (N,).
        height: Base height above ``ground`` [m].

    Returns:
        (x, y, ground + height, cos(ψ/2), 0, 0, sin(ψ/2)), shape (N, 7), float64.
    """
    xy, yaw, ground = (np.asarray(a, np.float64) for a in (xy, yaw, ground))
    out = np.zeros((len(xy), 7))
    out[:, :2] = xy
    out[:, 2] = ground + height
    out[:, 3] = np.cos(0.5 * yaw)
    out[:, 6] = np.sin(0.5 * yaw)
    return out


def square_offsets(half: float, step: float) -> np.ndarray:
    """Offsets [m] of a square grid of spacing ``step`` over [−half, half]², shape (K², 2)."""
    a = np.arange(-half, half + 0.5 * step, step)
    gx, gy = np.meshgrid(a, a, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def level_spawn(
    field: HeightField,
    xy: np.ndarray,
    *,
    allowed: Callable[[np.ndarray], np.ndarray] | None = None,
    footprint: float = SPAWN_FOOTPRINT,
    tolerance: float = SPAWN_LEVEL_TOLERANCE,
    search: float = SPAWN_SEARCH_RADIUS,
) -> np.ndarray:
    """The nearest level place to each spawn, where a standing Go2 has all four feet on one surface.

    NavEnv spawns its point body at a chain point (§5), which can lie on the edge of a ledge; a Go2
    placed there level at the highest cell stands with feet over the drop and falls at once (docs/go2.md,
    "Full-body"). This moves each spawn to the closest cell centre within ``search`` whose footprint
    square (±``footprint`` about it, any heading) spans at most ``tolerance`` in height and where
    ``allowed`` holds; a spawn already level stays put, one with no level place in reach too.

    Args:
        field: The terrain.
        xy: Spawn positions [m], shape (N, 2).
        allowed: Optional predicate on candidate positions (M, 2) → (M,) bool (e.g. feasible, finite φ).
        footprint: Half-side of the footprint square [m].
        tolerance: Largest height span under the footprint [m].
        search: Largest move [m].

    Returns:
        The spawns, shape (N, 2), float64.
    """
    xy = np.asarray(xy, np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (N, 2), got {xy.shape}")
    for name, v in (("footprint", footprint), ("tolerance", tolerance), ("search", search)):
        if not v >= 0:
            raise ValueError(f"{name} must be ≥ 0 m, got {v}")
    r = field.resolution
    moves = square_offsets(search, r)
    dist = np.linalg.norm(moves, axis=1)
    inside = dist <= search + 1e-9
    moves = moves[inside][np.argsort(dist[inside], kind="stable")]
    moves = np.concatenate([np.zeros((1, 2)), moves])  # exactly 0 first: a level spawn stays put
    foot = square_offsets(footprint, r)
    out = xy.copy()
    for i, p in enumerate(xy):
        cand = p + moves  # (M, 2)
        h = field.height_at(cand[:, None, 0] + foot[:, 0], cand[:, None, 1] + foot[:, 1])  # (M, F)
        ok = (h.max(axis=1) - h.min(axis=1)) <= tolerance
        if allowed is not None:
            ok &= np.asarray(allowed(cand), bool)
        hit = np.flatnonzero(ok)
        if hit.size:
            out[i] = cand[hit[0]]
    return out


def loco_proprio(qpos: np.ndarray, qvel: np.ndarray, action: np.ndarray, command: np.ndarray) -> np.ndarray:
    """π_loco's proprioceptive observation and command, exactly as :class:`~leap.go2.env.LocoEnv`'s.

    Args:
        qpos: MuJoCo positions, shape (N, 19) (free joint: position, quaternion w-x-y-z; 12 joints).
        qvel: MuJoCo velocities, shape (N, 18) (world linear, body angular, 12 joint velocities).
        action: The last applied (clipped) action, shape (N, 12).
        command: Twist command (v [m/s], ψ̇ [rad/s]), shape (N, 2).

    Returns:
        Base linear velocity in the body frame (3), body angular velocity (3), projected gravity (3),
        q − q_stand (12), q̇ (12), action (12), command (2): shape (N, 47), float64.
    """
    rot = quat_to_matrix(qpos[:, 3:7])
    v_body = np.einsum("nji,nj->ni", rot, qvel[:, 0:3])
    gravity = -rot[:, 2, :]
    return np.concatenate(
        [v_body, qvel[:, 3:6], gravity, qpos[:, 7:19] - STAND_POSE, qvel[:, 6:18], action, command], axis=1
    )


# -- π_loco's height scan from the fine belief map (§12) ---------------------------------------------
def observed_heights(
    stats: np.ndarray, origin: np.ndarray, resolution: float, points: np.ndarray, *, min_count: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean observed terrain height of the belief cells containing world points.

    Args:
        stats: Belief statistics (n, S1, S2, G, V), shape (N, 5, L, L), ``[n, c, iy, ix]`` (§8).
        origin: World cell (ix, iy) of stored cell [0, 0], shape (N, 2), int.
        resolution: The belief's cell size [m] (fine: 0.1 m).
        points: World xy [m], shape (N, K, 2).
        min_count: Point weight n from which a cell counts as observed (> 0).

    Returns:
        ``(height, observed)``: S1/n [m] (0 where unobserved), shape (N, K), float64; whether the
        point's cell lies in the grid with n ≥ ``min_count``, shape (N, K), bool.
    """
    stats = np.asarray(stats)
    n, _, size, _ = stats.shape
    if not min_count > 0:
        raise ValueError(f"min_count must be > 0, got {min_count}")
    points = np.asarray(points, np.float64)
    if points.ndim != 3 or points.shape[0] != n or points.shape[2] != 2:
        raise ValueError(f"points must have shape ({n}, K, 2), got {points.shape}")
    cell = np.floor(points / resolution).astype(np.int64) - np.asarray(origin, np.int64)[:, None, :]
    inside = ((cell >= 0) & (cell < size)).all(axis=-1)
    ix, iy = np.clip(cell[..., 0], 0, size - 1), np.clip(cell[..., 1], 0, size - 1)
    env = np.arange(n)[:, None]
    count = stats[env, 0, iy, ix].astype(np.float64)
    total = stats[env, 1, iy, ix].astype(np.float64)
    observed = inside & (count >= min_count)
    height = np.where(observed, total / np.where(observed, count, 1.0), 0.0)
    return height, observed


def fill_scan(height: np.ndarray, known: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Replace unknown scan heights by the lowest known height of the same scan (§12).

    Args:
        height: Heights [m], shape (N, K) (ignored where not ``known``).
        known: Which heights are known, shape (N, K), bool.
        fallback: Height [m] of scans with no known point at all, shape (N,).

    Returns:
        Heights [m], shape (N, K), float64.
    """
    lowest = np.where(known, height, np.inf).min(axis=1)
    lowest = np.where(np.isfinite(lowest), lowest, fallback)
    return np.where(known, height, lowest[:, None])


def scan_heights(
    belief_stats: np.ndarray,
    belief_origin: np.ndarray,
    points: np.ndarray,
    *,
    truth: HeightField,
    spawn_xy: np.ndarray,
    foot_z: np.ndarray,
    resolution: float = C.FINE.resolution,
    gt_radius: float = C.LOCO_SCAN_GT_RADIUS,
    min_count: float = OBSERVED_MIN_COUNT,
    all_truth: bool = False,
) -> np.ndarray:
    """Terrain heights under π_loco's scan points, read from the fine belief map (§12).

    Per point: within ``gt_radius`` of the episode's spawn, the ground truth (the column-model
    height of ``truth``); else the mean observed height S1/n of its fine-belief cell if observed
    (:data:`OBSERVED_MIN_COUNT`); else the lowest known (ground-truth or observed) height of the same
    scan — pessimistic: an unseen cell is taken as deep as the deepest thing seen nearby. A scan
    with no known point reads ``foot_z`` everywhere (flat ground at foot level, the belief's prior).

    Args:
        belief_stats: Fine belief statistics, shape (N, 5, L, L) (``BeliefState.stats`` as NumPy).
        belief_origin: ``BeliefState.origin``, shape (N, 2), int.
        points: Scan points in the world [m], shape (N, K, 2).
        truth: The tile's heightmap (ground truth).
        spawn_xy: The episode's spawn position [m], shape (N, 2).
        foot_z: Current foot level [m], shape (N,).
        resolution: Belief cell size [m].
        gt_radius: Ground-truth radius around the spawn [m].
        min_count: Observed threshold on the point weight n.
        all_truth: Read the ground truth everywhere (the GT oracle variant: the paper samples the
            scan "from BM_fine rather than the simulator (except for GT)").

    Returns:
        Heights [m], shape (N, K), float64.
    """
    points = np.asarray(points, np.float64)
    gt = truth.height_at(points[..., 0], points[..., 1])
    if all_truth:
        return gt
    height, observed = observed_heights(belief_stats, belief_origin, resolution, points, min_count=min_count)
    near = np.linalg.norm(points - np.asarray(spawn_xy, np.float64)[:, None, :], axis=-1) <= gt_radius
    return fill_scan(np.where(near, gt, height), near | observed, np.asarray(foot_z, np.float64))


# -- the environment ----------------------------------------------------------------------------------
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


# -- the protocol (§12, Table II) -------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class FullBodyEvalConfig:
    """Sizes and placement of a full-body evaluation (defaults: the paper's Table II protocol, §12)."""

    families: tuple[str, ...] = C.FAMILIES
    """Terrain families evaluated (§2)."""
    layouts: int = 20
    """Held-out layouts per family (tile seeds HELDOUT_SEED_OFFSET + k, as ``leap-eval``'s)."""
    episodes: int = 6
    """Episodes per layout and run: one batch of that many Go2s on the layout's MjModel."""
    difficulty: float = 1.0
    """Spawn distance d (§12: d = 1, the chain start x0*)."""
    eval_seed: int = 0
    """Base seed; layout batch b of a run uses SeedSequence([eval_seed, run seed, b]) as ``leap-eval``."""
    backend: str | None = None
    """leap backend of raycast and belief maps; None: the navigation policy's."""
    device: str = "cpu"
    """Torch device of the navigation tensors and policy (MuJoCo and π_loco run on the CPU)."""
    max_steps: int | None = None
    """Optional cap per episode [control steps] for quick runs (capped episodes count as timeouts)."""
    nthread: int = 1
    """MuJoCo rollout threads per batch."""
    workers: int = 1
    """Processes running layout batches side by side (:func:`evaluate_fullbody`); same outcomes as 1."""

    def __post_init__(self) -> None:
        check_families(self.families)
        if int(self.workers) < 1:
            raise ValueError(f"workers must be ≥ 1, got {self.workers}")
        for name in ("layouts", "episodes"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        if not 0.0 <= self.difficulty <= 1.0:
            raise ValueError(f"difficulty must lie in [0, 1], got {self.difficulty}")
        if self.max_steps is not None and int(self.max_steps) < 1:
            raise ValueError(f"max_steps must be ≥ 1 or None, got {self.max_steps}")
        if int(self.nthread) < 0:
            raise ValueError(f"nthread must be ≥ 0, got {self.nthread}")


def run_layout(
    run: Any,
    pool: TilePool,
    tile: int,
    rows: Sequence[tuple[str, int, int]],
    *,
    loco: LocoPolicy,
    seed: int,
    difficulty: float = 1.0,
    max_steps: int | None = None,
    nthread: int = 1,
    device: str = "cpu",
) -> list[dict]:
    """Run one layout's episodes to their ends, as one batch of Go2s on that layout's MjModel.

    Args:
        run: The navigation agent (``leap.learn.evaluate.Run``: its env config and controller).
        pool: Tile pool holding the layout.
        tile: The layout's index in ``pool``.
        rows: (family, layout seed, episode index) per episode (one Go2 each).
        loco: π_loco.
        seed: The batch's environment seed (spawn heading, actuation randomisation, sensor noise).
        difficulty: Spawn distance d ∈ [0, 1].
        max_steps: Optional cap [control steps]: episodes still running then are timeouts, ``capped``.
        nthread: MuJoCo rollout threads.
        device: Torch device.

    Returns:
        One outcome dict per row, in row order, with ``leap-eval``'s keys (method, seed, family,
        layout, episode, difficulty, outcome, success, fall, timeout, out_of_tile, capped, steps,
        time_to_goal [s] or None, episode_return, spawn_xy, end_xy), plus ``fall_cause``
        (:func:`fall_cause`; None unless the episode fell).
    """
    n = len(rows)
    if n < 1:
        raise ValueError("rows must hold at least one episode")
    cfg = replace(run.env, num_envs=n, initial_difficulty=float(difficulty), curriculum_step=0.0)
    env = FullBodyNavEnv(cfg, pool, tile=tile, loco=loco, device=device, seed=seed, nthread=nthread)
    outcomes: list[dict | None] = [None] * n
    try:
        ctrl = run.make_controller()
        obs = env.reset()
        running = torch.ones(n, dtype=torch.bool, device=env.device)
        ctrl.reset(env, running.clone())
        spawn = env.xy.clone()
        steps = 0
        while bool(running.any()):
            obs, _, _, _, info = env.step(ctrl.act(env, obs))
            steps += 1
            done = info["done"] & running
            capped = max_steps is not None and steps >= int(max_steps)
            finish = running.clone() if capped else done
            for j in finish.nonzero()[:, 0].tolist():
                ended = bool(done[j])
                outcomes[j] = outcome_record(
                    run,
                    info,
                    j,
                    row=rows[j],
                    difficulty=difficulty,
                    dt=cfg.dt,
                    ended=ended,
                    steps=steps,
                    spawn_xy=spawn[j].tolist(),
                    end_xy=(env.end_xy[j] if ended else env.xy[j]).tolist(),
                )
                outcomes[j]["fall_cause"] = env.fall_cause_at(j) if outcomes[j]["fall"] else None
            running &= ~finish
            ctrl.reset(env, info["done"])
    finally:
        env.close()
    return [o for o in outcomes if o is not None]


def evaluate_fullbody(
    runs: Sequence[Any],
    config: FullBodyEvalConfig,
    *,
    loco: LocoPolicy,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """The Table II protocol (§12) for every run: ``episodes`` episodes on each of ``layouts``
    held-out layouts per family at d = ``difficulty``, one batch per layout.

    Layouts, spawns and seeds are ``leap-eval``'s: the held-out tiles ``load_heldout_tiles`` (checked
    disjoint from the run's training tiles), NavEnv's spawn at the chain point of d with ψ0 ~ U[−π, π),
    and layout batch b (family-major) seeded SeedSequence([eval_seed, run.seed, b]) — the batches of
    ``leap-eval --batch-size <episodes>``. Each batch depends on nothing but its seed, so with
    ``config.workers`` > 1 the batches run in that many spawned processes (each loads the policies
    from their files and the layouts from the tile cache, which this process fills first) and the
    outcomes are the same as with one.

    Returns:
        Outcome dicts (:func:`run_layout`), runs in order, then families, layouts and episodes.
    """
    from leap.learn.evaluate import check_heldout, heldout_seeds, load_heldout_tiles

    if not runs:
        raise ValueError("runs must hold at least one navigation policy")
    keys = [(r.name, r.seed) for r in runs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"two runs share a (row, seed): {keys}")
    cfg = config
    seeds = heldout_seeds(cfg.layouts)
    tiles: dict[float, list] = {}
    pools: dict[tuple[float, str | None], TilePool] = {}
    jobs: list[_Batch] = []
    for r, run in enumerate(runs):
        check_heldout(seeds, run.training_seeds)
        backend = cfg.backend if cfg.backend is not None else run.backend
        if run.resolution not in tiles:  # solves (and caches) the layouts once, before any worker starts
            tiles[run.resolution] = load_heldout_tiles(
                cfg.families, cfg.layouts, resolution=run.resolution, backend=backend, device=cfg.device
            )
        key = (run.resolution, backend)
        if cfg.workers == 1 and key not in pools:
            pools[key] = TilePool.from_tiles(tiles[run.resolution], backend=backend, device=cfg.device)
        for f, fam in enumerate(cfg.families):
            for k, layout in enumerate(seeds):
                b = f * cfg.layouts + k
                state = np.random.SeedSequence([int(cfg.eval_seed), int(run.seed) % 2**32, b]).generate_state(
                    1
                )
                jobs.append(_Batch(r, backend, b, fam, int(layout), int(state[0])))

    def say(job: _Batch) -> None:
        if progress and job.index % cfg.layouts == 0:
            run = runs[job.run]
            progress(
                f"leap-go2 eval-nav: {run.name} seed {run.seed}: {job.family}, {cfg.layouts} layouts × "
                f"{cfg.episodes} episodes at d = {cfg.difficulty:g}"
            )

    if cfg.workers == 1:
        episodes: list[dict] = []
        for job in jobs:
            say(job)
            run = runs[job.run]
            episodes += _run_batch(run, pools[(run.resolution, job.backend)], job, cfg, loco)
        return episodes
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    sources = [run.source for run in runs]
    if not all(sources) or not loco.source:
        raise ValueError("workers > 1 needs every policy loaded from a file (Run.source, LocoPolicy.source)")
    with ProcessPoolExecutor(
        max_workers=min(cfg.workers, len(jobs)),
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(sources, loco.source, cfg),
    ) as pool:
        futures = [pool.submit(_worker_batch, job) for job in jobs]
        episodes = []
        for job, fut in zip(jobs, futures, strict=True):
            say(job)
            episodes += fut.result()
    return episodes


@dataclass(frozen=True)
class _Batch:
    """One layout batch of :func:`evaluate_fullbody`: run index, backend, pool index b, family,
    layout seed and batch seed."""

    run: int
    backend: str | None
    index: int
    family: str
    layout: int
    seed: int


def _run_batch(
    run: Any, pool: TilePool, job: _Batch, cfg: FullBodyEvalConfig, loco: LocoPolicy
) -> list[dict]:
    return run_layout(
        run,
        pool,
        job.index,
        [(job.family, job.layout, e) for e in range(cfg.episodes)],
        loco=loco,
        seed=job.seed,
        difficulty=cfg.difficulty,
        max_steps=cfg.max_steps,
        nthread=cfg.nthread,
        device=cfg.device,
    )


_WORKER: dict[str, Any] = {}
"""A worker process's policies, config and tile pools (:func:`_init_worker`)."""


def _init_worker(sources: list[str], loco_source: str, cfg: FullBodyEvalConfig) -> None:
    from leap.learn.evaluate import load_policy_run

    torch.set_num_threads(1)
    _WORKER.update(
        runs=[load_policy_run(src, device=cfg.device) for src in sources],
        loco=LocoPolicy.load(loco_source),
        cfg=cfg,
        pools={},
    )


def _worker_batch(job: _Batch) -> list[dict]:
    from leap.learn.evaluate import load_heldout_tiles

    run, cfg = _WORKER["runs"][job.run], _WORKER["cfg"]
    key = (run.resolution, job.backend)
    if key not in _WORKER["pools"]:  # read from the tile cache the parent filled
        tiles = load_heldout_tiles(
            cfg.families, cfg.layouts, resolution=run.resolution, backend=job.backend, device=cfg.device
        )
        _WORKER["pools"][key] = TilePool.from_tiles(tiles, backend=job.backend, device=cfg.device)
    return _run_batch(run, _WORKER["pools"][key], job, cfg, _WORKER["loco"])


# -- tables -------------------------------------------------------------------------------------------
def summarize_fullbody(episodes: Sequence[dict], families: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Table II statistics per row (variant) and family (§12).

    Per seed and family: success, fall and timeout % over that family's episodes and the median time
    to goal [s] over its successful episodes. Per seed, "mean": the mean of the family rates, and the
    median time to goal over all the seed's successful episodes. Per row: mean and population std
    over seeds of each rate, and the mean over seeds of the medians (seeds with a success only, as
    the paper's "median time to goal over successful episodes, averaged over seeds").

    Returns:
        ``{row: {"seeds": [...], "episodes": count, "families": {family | "mean": {"success": (m, s),
        "fall": (m, s), "timeout": (m, s), "median_time_to_goal": float | None}}}}``, rates in %.
    """
    from leap.learn.evaluate import _row_order

    out: dict[str, dict[str, Any]] = {}
    for name in _row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        seeds = sorted(set(e["seed"] for e in mine))
        per: dict[str, dict[str, list]] = {
            g: {"success": [], "fall": [], "timeout": [], "ttg": []} for g in (*families, "mean")
        }
        for seed in seeds:
            eps = [e for e in mine if e["seed"] == seed]
            rates = {}
            for fam in families:
                fe = [e for e in eps if e["family"] == fam]
                if not fe:
                    raise ValueError(f"row {name!r} seed {seed} has no episode on family {fam!r}")
                rates[fam] = {
                    k: 100.0 * sum(e[k] for e in fe) / len(fe) for k in ("success", "fall", "timeout")
                }
                times = [e["time_to_goal"] for e in fe if e["success"]]
                for k, v in rates[fam].items():
                    per[fam][k].append(v)
                if times:
                    per[fam]["ttg"].append(float(np.median(times)))
            for k in ("success", "fall", "timeout"):
                per["mean"][k].append(float(np.mean([rates[f][k] for f in families])))
            times = [e["time_to_goal"] for e in eps if e["success"]]
            if times:
                per["mean"]["ttg"].append(float(np.median(times)))
        out[name] = {
            "seeds": seeds,
            "episodes": len(mine),
            "families": {
                g: {
                    **{k: mean_std(per[g][k]) for k in ("success", "fall", "timeout")},
                    "median_time_to_goal": float(np.mean(per[g]["ttg"])) if per[g]["ttg"] else None,
                }
                for g in (*families, "mean")
            },
        }
    return out


def robustness_table(summaries: Sequence[tuple[float, dict[str, dict[str, Any]]]]) -> str:
    """Success against spawn distance (the Fig. 5 protocol, full body): one row per difficulty d, one
    column per variant, each cell the mean over families ``success (fall / timeout)`` in %.

    Args:
        summaries: ``(d, summarize_fullbody(...))`` per difficulty, in the order to print.
    """
    if not summaries:
        raise ValueError("summaries must hold at least one (difficulty, summary) pair")
    names = list(summaries[0][1])
    lines = [
        "Full-body success against spawn distance d: mean over families, success % (fall % / timeout %).",
        "",
        "| d | " + " | ".join(row_label(n) for n in names) + " |",
        "|---|" + ":---:|" * len(names),
    ]
    for d, summary in summaries:
        if list(summary) != names:
            raise ValueError(
                f"every difficulty needs the same variants {names}, d = {d:g} has {list(summary)}"
            )
        cells = []
        for n in names:
            m = summary[n]["families"]["mean"]
            cells.append(f"{m['success'][0]:.0f} ({m['fall'][0]:.0f} / {m['timeout'][0]:.0f})")
        lines.append(f"| {d:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table(
    summary: dict[str, dict[str, Any]], families: Sequence[str], *, config: FullBodyEvalConfig | None = None
) -> str:
    """Table II in Markdown: success % (mean ± std over seeds) with the median time to goal [s] in
    parentheses, per family (rows) and variant (columns), then the fall and timeout rates."""
    names = list(summary)
    lines = []
    if config is not None:
        seeds = ", ".join(f"{row_label(n)} {len(summary[n]['seeds'])}" for n in names)
        lines += [
            f"Full-body transfer (Go2 in MuJoCo): goal-reach success (%, mean ± std over seeds) and, in "
            f"parentheses, the median time to goal (s) over successful episodes, averaged over seeds; "
            f"{config.episodes} episodes on each of {config.layouts} held-out layouts per family at "
            f"d = {config.difficulty:g}. Seeds: {seeds}.",
            "",
        ]
    head = ["", *[row_label(n) for n in names]]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * len(names)) + "|")

    def ttg(v: float | None) -> str:
        return "—" if v is None else f"{v:.1f}"

    for g in (*families, "mean"):
        cells = []
        for n in names:
            st = summary[n]["families"][g]
            m, s = st["success"]
            cells.append(f"{m:.1f} ± {s:.1f} ({ttg(st['median_time_to_goal'])})")
        label = "*mean*" if g == "mean" else f"`{g}`"
        lines.append("| " + " | ".join([label, *cells]) + " |")
    lines += ["", "Fall % / timeout % (mean over seeds).", ""]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * len(names)) + "|")
    for g in (*families, "mean"):
        cells = [
            f"{summary[n]['families'][g]['fall'][0]:.1f} / {summary[n]['families'][g]['timeout'][0]:.1f}"
            for n in names
        ]
        label = "*mean*" if g == "mean" else f"`{g}`"
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(
    episodes: Sequence[dict],
    runs: Sequence[Any],
    config: FullBodyEvalConfig,
    loco: LocoPolicy,
    out_dir: str | os.PathLike,
) -> dict[str, Path]:
    """Write ``table.md`` (Table II) and ``results.json`` (settings, runs, summary, every episode)
    into ``out_dir`` atomically; return their paths."""
    from leap.learn.evaluate import heldout_seeds, write_text_atomic

    out = Path(out_dir)
    summary = summarize_fullbody(episodes, config.families)
    doc = {
        "protocol": "SPEC §12 full body (paper Table II)",
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "heldout_seeds": heldout_seeds(config.layouts),
        "loco_policy": loco.source,
        "loco_action_scale": loco.action_scale,
        "standing_base_height_m": standing_base_height(),
        "seeds_per_variant": {n: s["seeds"] for n, s in summary.items()},
        "runs": runs_json(runs),
        "summary": summary,
        "episodes": list(episodes),
    }
    return {
        "table": write_text_atomic(out / "table.md", markdown_table(summary, config.families, config=config)),
        "json": write_text_atomic(out / "results.json", json.dumps(json_safe(doc), indent=1) + "\n"),
    }


def main_eval_nav(
    *,
    checkpoints: Sequence[str],
    loco_policy: str | None,
    config: FullBodyEvalConfig,
    out: str | os.PathLike,
    quiet: bool = False,
) -> tuple[dict[str, dict[str, Any]], dict[str, Path]]:
    """``leap-go2 eval-nav``'s work: load the policies, run :func:`evaluate_fullbody`, write the outputs.

    Args:
        checkpoints: Navigation policy files or ``shipped:<variant>``; empty: every shipped policy.
        loco_policy: π_loco policy file; None: the shipped ``leap/go2/data/pi_loco.pt``.
        config: Protocol sizes.
        out: Output directory.
        quiet: No progress lines on stderr.

    Returns:
        ``(summary, paths)``.
    """
    from leap.learn.evaluate import load_policy_run, shipped_name, shipped_policies

    if not checkpoints:
        shipped = shipped_policies()
        if not shipped:
            raise ValueError("no --checkpoint given and this installation ships no navigation policies")
        order = {v: i for i, v in enumerate(("passive", "sweep", "active", "gt"))}
        checkpoints = [shipped_name(v) for v in sorted(shipped, key=lambda v: (order.get(v, 9), v))]
    runs = [load_policy_run(c, device=config.device) for c in checkpoints]
    loco = LocoPolicy.load(loco_policy)
    say = None if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    episodes = evaluate_fullbody(runs, config, loco=loco, progress=say)
    paths = write_outputs(episodes, runs, config, loco, out)
    return summarize_fullbody(episodes, config.families), paths
