"""Helpers of the environment tests: hand-made solved tiles and small environments.

``solved_tile`` builds a tile the way ``leap.terrain`` does (feasible mask and cost fields from
``leap.terrain.cost``, φ from the NumPy backend's eikonal solver) but takes the waypoint chain as an
explicit polyline, so the physics tests do not depend on the chain tracer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

import leap
from leap.learn.env import NavEnv, TilePool, cpu_test_config
from leap.learn.env.dynamics import body_attitude
from leap.terrain.cost import cost_fields, feasible_mask, goal_mask_for

RES = 0.05
"""Resolution of the hand-made tiles [m] (coarser than 0.025 m to keep the tests fast)."""


@dataclass
class HandTile:
    family: str
    seed: int
    resolution: float
    heights: np.ndarray
    spawn_xy: np.ndarray
    spawn_yaw: float
    goal_xy: np.ndarray
    goal_z: float
    features: dict[str, Any] = field(default_factory=dict)


@dataclass
class HandChain:
    points: np.ndarray
    arclength: np.ndarray

    @property
    def length(self) -> float:
        return float(self.arclength[-1])


@dataclass
class HandSolved:
    tile: HandTile
    feasible: np.ndarray
    cost: np.ndarray
    slope: np.ndarray
    phi: np.ndarray
    chain: HandChain
    phi_spawn: float


def solved_tile(
    heights: np.ndarray, *, goal_xy, chain, family: str = "pillars", seed: int = 0, resolution: float = RES
) -> HandSolved:
    """A solved tile from a heightmap, a goal and a hand-made chain (start → goal) [m]."""
    h = np.asarray(heights, np.float32)
    feas = feasible_mask(h, resolution=resolution)
    cost, slope = cost_fields(h, feas, resolution=resolution)
    goal = goal_mask_for(h.shape, goal_xy, resolution=resolution)
    phi = leap.get_backend("numpy").eikonal(cost[None], slope[None], goal[None], resolution=resolution)[0]
    pts = np.asarray(chain, np.float32)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]).astype(np.float32)
    ix, iy = (int(np.floor(c / resolution)) for c in pts[0])
    gx, gy = (int(np.floor(c / resolution)) for c in goal_xy)
    tile = HandTile(
        family=family,
        seed=seed,
        resolution=resolution,
        heights=h,
        spawn_xy=pts[0],
        spawn_yaw=0.0,
        goal_xy=np.asarray(goal_xy, np.float32),
        goal_z=float(h[gy, gx]) + 1.0,
    )
    return HandSolved(
        tile=tile,
        feasible=feas,
        cost=cost,
        slope=slope,
        phi=phi,
        chain=HandChain(points=pts, arclength=arc),
        phi_spawn=float(phi[iy, ix]),
    )


def flat_heights(extent=(4.0, 3.0), resolution: float = RES, z: float = 0.0) -> np.ndarray:
    """A flat (H, W) heightmap of the given extent (x, y) [m]."""
    w, h = round(extent[0] / resolution), round(extent[1] / resolution)
    return np.full((h, w), z, np.float32)


def paint(
    h: np.ndarray, x0: float, x1: float, y0: float, y1: float, z: float, resolution: float = RES
) -> None:
    """Set the cells whose centres lie in [x0, x1) × [y0, y1) to height z (in place)."""
    ys, xs = (np.arange(n) * resolution + resolution / 2 for n in h.shape)
    m = (xs[None, :] >= x0) & (xs[None, :] < x1) & (ys[:, None] >= y0) & (ys[:, None] < y1)
    h[m] = z


def make_env(tiles, *, device: str = "cpu", seed: int = 0, **cfg) -> NavEnv:
    """A small NavEnv on the NumPy backend (cpu_test_config + overrides)."""
    pool = (
        tiles if isinstance(tiles, TilePool) else TilePool.from_tiles(tiles, backend="numpy", device=device)
    )
    return NavEnv(cpu_test_config(**cfg), pool, device=device, seed=seed)


def set_pose(env: NavEnv, xy, yaw) -> None:
    """Teleport every environment to (xy, yaw) and restart its φ bookkeeping there."""
    n = env.num_envs
    env.xy = torch.as_tensor(xy, dtype=torch.float32).reshape(-1, 2).expand(n, 2).clone()
    env.yaw = torch.as_tensor(yaw, dtype=torch.float32).reshape(-1).expand(n).clone()
    env.z = env.pool.height_at(env.tile, env.xy)
    env.rot = body_attitude(env.pool, env.tile, env.xy, env.yaw)  # camera pose and gravity follow
    env.phi = env.pool.phi_at(env.tile, env.xy)
    env.phi0 = env.phi.clone()
    env.budget = torch.full_like(env.budget, 10_000)
