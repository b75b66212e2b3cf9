"""π_loco's observation inside the full-body environment (§12): proprioception, and the 19-point
actor height scan read from the **fine belief map** instead of the simulator.

Per scan point (yaw-aligned at the real base pose, along the commanded arc, as in
:mod:`leap.go2.scan`): within ``C.LOCO_SCAN_GT_RADIUS`` of the episode's spawn the ground truth;
else the fine belief cell containing the point, read as its mean observed height S1/n if
n ≥ :data:`OBSERVED_MIN_COUNT`; else the lowest known height of the same scan; a scan with nothing
known reads the current foot level. The GT variant reads the ground truth everywhere.
"""

from __future__ import annotations

import numpy as np

from leap import constants as C
from leap.go2.model import STAND_POSE, HeightField
from leap.go2.rules import quat_to_matrix

OBSERVED_MIN_COUNT = 1e-3
"""A fine-belief cell is *observed* when its decayed point weight n is at least this (§8 stats).
Decay scales n and S1 alike, so S1/n stays the mean observed height however old the evidence; 1e−3 is
one point seen ≈ 95 control steps (9.5 s) ago at α_f = 0.93, or a diffusion spill (λ = 0.01) of 0.1
points from a neighbour. Below it the cell counts as unobserved (exactly 0 in a never-seen cell)."""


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
