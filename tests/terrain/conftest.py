"""Shared helpers for the terrain tests: a level-gaze depth camera at the spawn (§6, §7)."""

from __future__ import annotations

import math

import numpy as np

import leap
from leap import constants as C
from leap.camera import D435
from leap.terrain.tile import Tile


def level_gaze_hits(tile: Tile, *, yaw: float | None = None) -> np.ndarray:
    """Cells hit by a D435 at the spawn with tilt 0 and pan 0, heading ``yaw`` (default: the goal).

    The camera sits 0.3 m ahead of and 0.4 m above the body centre at x0* (z = ground height,
    level body, §6). Each ray's hit is attributed to the column it entered: the cell containing
    the hit point nudged 0.1 mm further along the ray (so a wall hit belongs to the taller column,
    a top hit to its own cell).

    Returns:
        Number of rays hitting each cell, shape (H, W), int64.
    """
    if yaw is None:
        yaw = math.atan2(tile.goal_xy[1] - tile.spawn_xy[1], tile.goal_xy[0] - tile.spawn_xy[0])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    body = np.array([*tile.spawn_xy, float(tile.height_at(tile.spawn_xy))])
    origin = body + rot @ np.array(C.CAMERA_OFFSET)
    be = leap.get_backend("numpy")
    scene = be.scene(tile.heights[None].astype(np.float32), resolution=tile.resolution)
    dirs = D435.directions()
    ranges, _ = be.raycast(scene, np.zeros(1, np.int64), origin[None].astype(np.float32),
                           rot[None].astype(np.float32), dirs, np.zeros((1, 4), np.float32))
    t = ranges[0].astype(np.float64)
    ok = np.isfinite(t)
    d = dirs[ok].astype(np.float64) @ rot.T
    p = origin + (t[ok, None] + 1e-4) * d
    h, w = tile.shape
    ix = np.clip(np.floor(p[:, 0] / tile.resolution).astype(int), 0, w - 1)
    iy = np.clip(np.floor(p[:, 1] / tile.resolution).astype(int), 0, h - 1)
    counts = np.zeros((h, w), np.int64)
    np.add.at(counts, (iy, ix), 1)
    return counts
