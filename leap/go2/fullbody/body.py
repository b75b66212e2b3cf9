"""The Go2 as the navigation body: its body frame, the spawn placement (§12 "Full body").

**Body frame.** The navigation body frame is the Go2's base (trunk) frame moved down its own z axis
by the standing base height h0 (:func:`standing_base_height`, ≈ 0.29 m): origin
b = p_base − h0 · R_base e_z, rotation R_base. So (xy, z) = b is the foot level under the trunk of a
robot standing at its nominal height (on level ground exactly the terrain height, as NavEnv's
z_t = h at the centre cell), yaw = atan2(R₁₀, R₀₀), and the attitude is the real one.

**Spawns.** A chain point where a point body can stand may be a ledge's edge where a Go2 cannot:
:func:`level_spawn` moves it to level ground for the Go2's footprint.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from leap.go2.model import STAND_POSE, HeightField, build_model
from leap.go2.rules import SPAWN_CLEARANCE as LOCO_SPAWN_CLEARANCE

SPAWN_CLEARANCE = LOCO_SPAWN_CLEARANCE
"""The Go2 is spawned with its lowest foot this far above the highest terrain under it [m]
(LocoEnv's respawn clearance, :data:`leap.go2.rules.SPAWN_CLEARANCE`)."""
SPAWN_FOOTPRINT = 0.3
"""Half-side [m] of the square around the spawn whose highest cell sets the spawn height (the feet
lie within ±0.2 m × ±0.15 m of the base)."""
SPAWN_LEVEL_TOLERANCE = 0.05
"""A spawn is *level* when the terrain under its footprint square spans at most this [m]."""
SPAWN_SEARCH_RADIUS = 1.0
"""How far [m] :func:`level_spawn` may move a spawn to find level ground."""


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
