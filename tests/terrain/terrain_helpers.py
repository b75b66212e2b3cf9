"""Helpers for the terrain tests: a depth camera on the tile (§6, §7) and straight lines."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

import leap
from leap import constants as C
from leap.backends.numpy import NumpyBackend
from leap.camera import D435
from leap.terrain.primitives import Disk, Rect, shapes_mask
from leap.terrain.tile import Tile


@dataclass(frozen=True)
class Gaze:
    """The hits of one camera image: exact hit points and the columns they land on."""

    points: np.ndarray
    """Hit points [m], shape (M, 3), float64 (rays with no hit within range dropped)."""
    ix: np.ndarray
    """Column (cell x index) each hit lands on, shape (M,)."""
    iy: np.ndarray
    """Column (cell y index) each hit lands on, shape (M,)."""


def gaze(
    tile: Tile, *, body_xy: tuple[float, float] | None = None, yaw: float | None = None, tilt: float = 0.0
) -> Gaze:
    """Raycast a D435 on a level body with pan 0 (§6, §7), using the NumPy raycaster.

    The camera sits 0.3 m ahead of and 0.4 m above the body centre (z = ground height under the
    body); ``tilt`` [rad] rotates it about its y axis (negative = looking down). Each hit is
    attributed to the column it lands on (§1 column model): its top, or a wall of it.

    Args:
        tile: The terrain.
        body_xy: Body centre [m] (default: the spawn x0*).
        yaw: Heading [rad] (default: from the body towards the goal).
        tilt: Camera tilt [rad].
    """
    bx, by = tile.spawn_xy if body_xy is None else body_xy
    if yaw is None:
        yaw = math.atan2(tile.goal_xy[1] - by, tile.goal_xy[0] - bx)
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ct, st = math.cos(-tilt), math.sin(-tilt)
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    rot = rz @ ry
    origin = np.array([bx, by, float(tile.height_at((bx, by)))]) + rz @ np.array(C.CAMERA_OFFSET)
    be = leap.get_backend("numpy")
    scene = be.scene(np.ascontiguousarray(tile.heights[None]), resolution=tile.resolution)
    dirs = D435.directions()
    ranges, _ = be.raycast(
        scene,
        np.zeros(1, np.int64),
        origin[None].astype(np.float32),
        rot[None].astype(np.float32),
        dirs,
        np.zeros((1, 4), np.float32),
    )
    t = ranges[0].astype(np.float64)
    ok = np.isfinite(t)
    d = dirs[ok].astype(np.float64) @ rot.T
    points = origin + t[ok, None] * d
    h, w = tile.shape

    def cell(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.clip(np.floor(q[:, 0] / tile.resolution).astype(int), 0, w - 1),
            np.clip(np.floor(q[:, 1] / tile.resolution).astype(int), 0, h - 1),
        )

    # The column hit is the one whose solid holds the point: the cell containing it if that column
    # reaches the point's height (a top hit, or the wall of that column), else the cell just beyond
    # along the ray (a wall hit computed a hair on the air side of the wall).
    ix0, iy0 = cell(points)
    ix1, iy1 = cell(points + 1e-4 * d)
    own = tile.heights[iy0, ix0] >= points[:, 2] - 1e-4
    ix, iy = np.where(own, ix0, ix1), np.where(own, iy0, iy1)
    return Gaze(points=points, ix=ix, iy=iy)


def deck_hits(tile: Tile, name: str, g: Gaze) -> int:
    """Number of hits landing on the columns of feature ``name`` (its tops or walls)."""
    return int(tile.feature_mask(name)[g.iy, g.ix].sum())


def pit_looks(tile: Tile, name: str, g: Gaze, *, below: float = 0.05) -> int:
    """Number of hits that look into the pits of feature ``name``.

    A hit looks into a pit when its exact point lies in the pit's closed footprint (grown by
    1 mm, so the walls bounding the pit count) more than ``below`` [m] under the rim: the lowest
    deck or ground within 0.3 m of the pit (cells more than Δh_max above the pit floor).
    """
    n = 0
    for shape in tile.feature_shapes(name):
        pit = shapes_mask([shape], tile.extent, tile.resolution)
        grown = shapes_mask([_grow(shape, 0.3)], tile.extent, tile.resolution) & ~pit
        floor = float(tile.heights[pit].min())
        around = tile.heights[grown]
        rim = float(around[around > floor + C.DH_MAX].min())
        inside = _grow(shape, 1e-3).contains(g.points[:, 0], g.points[:, 1])
        n += int((inside & (g.points[:, 2] < rim - below)).sum())
    return n


def _grow(shape: Rect | Disk, by: float) -> Rect | Disk:
    if isinstance(shape, Rect):
        return replace(shape, length=shape.length + 2 * by, width=shape.width + 2 * by)
    return replace(shape, radius=shape.radius + by, inner=max(0.0, shape.inner - by))


def line_cells(tile: Tile, a: tuple[float, float], b: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(ix, iy) of the cells the segment a → b passes through (sampled every r/8)."""
    n = int(math.hypot(b[0] - a[0], b[1] - a[1]) / (tile.resolution / 8)) + 2
    t = np.linspace(0.0, 1.0, n)[:, None]
    return tile.cell_of(np.asarray(a) + t * (np.asarray(b) - np.asarray(a)))


class CountingBackend(NumpyBackend):
    """The NumPy reference, counting eikonal solves and the tiles in each (to check batching/caching)."""

    name = "numpy"

    def __init__(self) -> None:
        self.batches: list[int] = []

    def _eikonal(self, cost, slope, goal_mask, resolution, samples, tol, max_sweeps):
        self.batches.append(int(cost.shape[0]))
        return super()._eikonal(cost, slope, goal_mask, resolution, samples, tol, max_sweeps)
