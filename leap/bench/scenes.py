"""Benchmark inputs: terrain tiles of each family and camera poses over them.

Poses are drawn the way the environment produces them: the camera 0.4 m above the ground at a
uniformly drawn position on the tile (0.5 m away from the border), yaw uniform, pan uniform in
±85°, tilt uniform in [−60°, 10°] (mostly looking ahead and down, as a navigating agent does).
"""

from __future__ import annotations

import math

import numpy as np

from leap import constants as C


def family_heights(
    family: str, num_tiles: int, *, resolution: float = C.TILE_RESOLUTION, seed_offset: int = 0
) -> np.ndarray:
    """Heights of ``num_tiles`` instances of ``family`` (seeds seed_offset + 0..T−1), shape (T, H, W)."""
    from leap.terrain.families import generate

    return np.stack(
        [generate(family, seed_offset + k, resolution=resolution).heights for k in range(num_tiles)]
    ).astype(np.float32)


def camera_poses(
    heights: np.ndarray, resolution: float, num_envs: int, *, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random camera poses over the tiles.

    Returns:
        tile (N,) int32, origins (N, 3) float32 [m], rotations (N, 3, 3) float32 (camera-to-world;
        camera frame x forward, y left, z up).
    """
    T, H, W = heights.shape
    tile = (np.arange(num_envs) % T).astype(np.int32)
    margin = 0.5
    x = rng.uniform(margin, W * resolution - margin, num_envs)
    y = rng.uniform(margin, H * resolution - margin, num_envs)
    ix = np.clip((x / resolution).astype(int), 0, W - 1)
    iy = np.clip((y / resolution).astype(int), 0, H - 1)
    z = heights[tile, iy, ix] + C.CAMERA_OFFSET[2]
    yaw = rng.uniform(-math.pi, math.pi, num_envs) + rng.uniform(-C.PAN_LIMIT, C.PAN_LIMIT, num_envs)
    tilt = rng.uniform(-C.TILT_LIMIT, math.radians(10.0), num_envs)
    cy, sy = np.cos(yaw), np.sin(yaw)
    ct, st = np.cos(-tilt), np.sin(-tilt)
    rz = np.zeros((num_envs, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cy, -sy, sy, cy, 1.0
    ry = np.zeros((num_envs, 3, 3))
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 1, 1], ry[:, 2, 0], ry[:, 2, 2] = ct, st, 1.0, -st, ct
    rot = (rz @ ry).astype(np.float32)
    origins = np.stack([x, y, z], -1).astype(np.float32)
    return tile, origins, rot
