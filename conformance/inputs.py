"""Random inputs that look like what the ops see in training, small enough for a 2-core CPU.

* :func:`blocky_heights` — tiles of blocky columns (flat tops, shared heights), slopes and ramps,
  pits, and optional jitter: the column model's hard cases (walls, plateaus, drops) in a few cells.
* :func:`cost_fields` — (cost, slope) for the eikonal from heights, by ``leap.terrain.cost``
  (§3 feasibility, §4 a(x) and s(x)).
* :func:`cameras` — camera poses above the terrain (some outside the tile) with goal spheres.
* :func:`off_boundary` — coordinates kept ≥ 5 % of a cell away from cell boundaries.

All arrays are NumPy, float32 where the API wants float32.
"""

from __future__ import annotations

import math

import numpy as np

from leap import constants as C
from leap.terrain import cost as terrain_cost


def blocky_heights(
    rng: np.random.Generator, num_tiles: int, height: int, width: int, *, jitter: bool = True
) -> np.ndarray:
    """Random terrain of blocky columns, slopes and pits.

    Args:
        rng: Random generator.
        num_tiles: T.
        height: H [cells].
        width: W [cells].
        jitter: Add ±1 cm noise to half of the tiles (else all tops are exactly flat).

    Returns:
        Heights [m], shape (T, H, W), float32, in about [−2, 2].
    """
    tiles = np.zeros((num_tiles, height, width), np.float64)
    iy, ix = np.mgrid[0:height, 0:width]
    for t in range(num_tiles):
        h = tiles[t]
        # A gentle plane, so that no two tiles share the ground level.
        gx, gy = rng.uniform(-0.02, 0.02, size=2)
        h += rng.uniform(-0.2, 0.2) + gx * ix + gy * iy
        # Blocky columns: rectangles with flat tops on a 5 cm grid (shared heights, plateaus).
        for _ in range(rng.integers(6, 14)):
            w, d = rng.integers(1, max(2, width // 6), size=2)
            x0, y0 = rng.integers(0, width), rng.integers(0, height)
            h[y0 : y0 + d, x0 : x0 + w] = np.round(rng.uniform(0.05, 1.5) / 0.05) * 0.05
        # A ramp: a rectangle whose height rises along x or y.
        x0, y0 = rng.integers(0, width // 2), rng.integers(0, height // 2)
        x1, y1 = x0 + rng.integers(4, 24), y0 + rng.integers(4, 24)  # ≤ 24 cells: rise ≤ 1.9 m
        k = rng.uniform(0.02, 0.08)
        ramp = k * ((ix - x0) if rng.random() < 0.5 else (iy - y0))
        box = (ix >= x0) & (ix < x1) & (iy >= y0) & (iy < y1)
        h[box] = ramp[box]
        # Pits.
        for _ in range(rng.integers(1, 4)):
            w, d = rng.integers(1, max(2, width // 8), size=2)
            x0, y0 = rng.integers(0, width), rng.integers(0, height)
            h[y0 : y0 + d, x0 : x0 + w] -= rng.uniform(0.5, 2.0)
        if jitter and t % 2 == 1:
            h += rng.uniform(-0.01, 0.01, size=h.shape)
    return tiles.astype(np.float32)


# ------------------------------------------------------------------------------------------------
# Eikonal inputs
# ------------------------------------------------------------------------------------------------
def cost_fields(heights: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic cost a(x) (+inf infeasible) and slope s(x) of every tile, by the project's §3/§4 pipeline.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        resolution: Cell size r [m].

    Returns:
        ``(cost, slope)``: shape (T, H, W) float32 (≥ 1 or +inf) and (T, H, W, 2) float32, finite.
    """
    costs, slopes = [], []
    for h in heights:
        feasible = terrain_cost.feasible_mask(h, resolution=resolution)
        a, s = terrain_cost.cost_fields(h, feasible, resolution=resolution)
        costs.append(a)
        slopes.append(s)
    return np.stack(costs).astype(np.float32), np.stack(slopes).astype(np.float32)


def goal_discs(
    rng: np.random.Generator, cost: np.ndarray, resolution: float, radius: float = 0.3
) -> np.ndarray:
    """A goal disc of ``radius`` [m] around a random feasible cell of each tile, shape (T, H, W), bool."""
    goal = np.zeros(cost.shape, bool)
    _, h, w = cost.shape
    iy, ix = np.mgrid[0:h, 0:w]
    for t in range(cost.shape[0]):
        feasible = np.argwhere(np.isfinite(cost[t]))
        cy, cx = feasible[rng.integers(len(feasible))] if len(feasible) else (h // 2, w // 2)
        goal[t] = (ix - cx) ** 2 + (iy - cy) ** 2 <= (radius / resolution) ** 2
    return goal


# ------------------------------------------------------------------------------------------------
# Raycast inputs
# ------------------------------------------------------------------------------------------------
def rotation(yaw: float, tilt: float, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation Rz(yaw)·Ry(−tilt)·Rx(roll) (tilt < 0 looks down), shape (3, 3), float64."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    ct, st = math.cos(-tilt), math.sin(-tilt)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def cameras(
    rng: np.random.Generator,
    heights: np.ndarray,
    resolution: float,
    num_envs: int,
    *,
    outside: int = 1,
    no_goal: int = 1,
) -> dict[str, np.ndarray]:
    """Camera poses and goal spheres over random tiles.

    Cameras hover 0.35–1.2 m above the terrain under them, yaw uniform, tilt in [−60°, 15°], a few
    degrees of roll; the first ``outside`` environments stand outside the tile looking in. Goal
    spheres (radius 0.5 m) float 0.5–2.5 m above the terrain, half of them 2–6 m in front of the
    camera; the last ``no_goal`` environments have radius 0 (no sphere).

    Returns:
        ``tile`` (N,) int32, ``origins`` (N, 3), ``rotations`` (N, 3, 3), ``goals`` (N, 4), float32.
    """
    n_tiles, h, w = heights.shape
    size = np.array([w, h]) * resolution
    tile = rng.integers(0, n_tiles, size=num_envs).astype(np.int32)
    origins = np.zeros((num_envs, 3))
    rotations = np.zeros((num_envs, 3, 3))
    goals = np.zeros((num_envs, 4))

    def ground(t: int, xy: np.ndarray) -> float:
        cx, cy = np.clip(np.floor(xy / resolution).astype(int), 0, [w - 1, h - 1])
        return float(heights[t, cy, cx])

    for n in range(num_envs):
        yaw = rng.uniform(-math.pi, math.pi)
        if n < outside:
            # Outside the tile, 0.5–2 m beyond a random edge, looking back at the tile centre.
            side = rng.integers(4)
            xy = rng.uniform(0.1, 0.9, size=2) * size
            margin = rng.uniform(0.5, 2.0)
            xy[side % 2] = -margin if side < 2 else size[side % 2] + margin
            to_centre = size / 2 - xy
            yaw = math.atan2(to_centre[1], to_centre[0]) + rng.uniform(-0.3, 0.3)
            z = rng.uniform(0.5, 2.0)
        else:
            xy = rng.uniform(0.05, 0.95, size=2) * size
            z = ground(tile[n], xy) + rng.uniform(0.35, 1.2)
        origins[n] = (*xy, z)
        rotations[n] = rotation(
            yaw, rng.uniform(math.radians(-60), math.radians(15)), rng.uniform(-0.08, 0.08)
        )
        if rng.random() < 0.5:
            gxy = (
                xy + rng.uniform(2.0, 6.0) * np.array([math.cos(yaw), math.sin(yaw)]) + rng.normal(0, 0.5, 2)
            )
        else:
            gxy = rng.uniform(0.0, 1.0, size=2) * size
        gz = ground(tile[n], np.clip(gxy, 0, size - 1e-6)) + rng.uniform(0.5, 2.5)
        goals[n] = (*gxy, gz, C.GOAL_RADIUS if n < num_envs - no_goal else 0.0)
        if np.linalg.norm(goals[n, :3] - origins[n]) < C.GOAL_RADIUS + 0.1:
            goals[n, 2] += 2.0  # keep the origin outside the sphere
    return {
        "tile": tile,
        "origins": origins.astype(np.float32),
        "rotations": rotations.astype(np.float32),
        "goals": goals.astype(np.float32),
    }


# ------------------------------------------------------------------------------------------------
# Belief inputs
# ------------------------------------------------------------------------------------------------
def off_boundary(rng: np.random.Generator, xy: np.ndarray, resolution: float) -> np.ndarray:
    """Move world xy [m] into the same cell, 5–95 % across it, so floor(xy / r) is unambiguous in float32.

    Args:
        rng: Random generator.
        xy: Positions [m], shape (..., 2), float.
        resolution: Cell size r [m].

    Returns:
        Positions [m], shape (..., 2), float32.
    """
    cell = np.floor(np.asarray(xy, np.float64) / resolution)
    return ((cell + rng.uniform(0.05, 0.95, size=cell.shape)) * resolution).astype(np.float32)


def terrain_z(xy: np.ndarray) -> np.ndarray:
    """A smooth-plus-steps height field z(x, y) [m] for synthetic belief points, shape xy.shape[:-1]."""
    x, y = xy[..., 0], xy[..., 1]
    return (
        0.3 * np.sin(0.7 * x)
        + 0.2 * np.cos(0.5 * y)
        + 0.5 * (np.floor(x / 1.3) % 2)
        - 0.8 * ((x + y) % 7 < 0.6)
    )
