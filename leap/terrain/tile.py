"""Terrain tiles: a heightmap with its spawn, goal and decisive features (§1, §2), and solved tiles (§4, §5)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from leap.terrain.primitives import Shape, shape_from_json, shapes_mask

if TYPE_CHECKING:
    from leap.terrain.chain import Chain

__all__ = ["SolvedTile", "Tile"]


@dataclass(frozen=True, kw_only=True, eq=False)
class Tile:
    """One procedurally generated terrain instance (§2).

    Attributes:
        family: Terrain family, one of ``leap.constants.FAMILIES``.
        seed: Instance seed (training 0..99, held-out ``HELDOUT_SEED_OFFSET + k``).
        resolution: Cell size r [m].
        heights: Terrain heights [m], shape (H, W), float32, ``h[iy, ix]``; (400, 640) for the
            16 × 10 m tile at r = 0.025 m (§1). Made read-only in place (not copied).
        spawn_xy: Nominal spawn x0* in the world frame [m].
        spawn_yaw: Heading hint at x0* [rad] (towards the goal; episodes draw ψ0 ~ U[−π, π), §5).
        goal_xy: Goal position on the ground [m].
        goal_z: Centre height of the goal marker sphere (radius 0.5 m) [m], floating above the
            ground at the goal (§7).
        features: The decisive features, JSON-compatible: feature name → a shape record
            (``{"shape": "rect", "centre": [x, y], "size": [length, width], "angle": a}`` or
            ``{"shape": "disk", "centre": [x, y], "radius": R, "inner": R0}``) or a list of them;
            plus ``"notes"`` (a dict of scalars such as the decoy's index).
    """

    family: str
    seed: int
    resolution: float
    heights: np.ndarray
    spawn_xy: tuple[float, float]
    spawn_yaw: float
    goal_xy: tuple[float, float]
    goal_z: float
    features: dict[str, Any]

    def __post_init__(self) -> None:
        h = self.heights
        if not (isinstance(h, np.ndarray) and h.dtype == np.float32 and h.ndim == 2):
            raise TypeError(
                f"heights must be a float32 numpy array of shape (H, W), got "
                f"{type(h).__name__} {getattr(h, 'dtype', '')} {getattr(h, 'shape', '')}"
            )
        if not np.isfinite(h).all():
            raise ValueError("heights must be finite")
        h.flags.writeable = False

    # -- geometry ------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the heightmap."""
        return int(self.heights.shape[0]), int(self.heights.shape[1])

    @property
    def extent(self) -> tuple[float, float]:
        """Tile size (x, y) [m]: (W·r, H·r), (16, 10) for the standard tile."""
        h, w = self.shape
        return w * self.resolution, h * self.resolution

    @property
    def goal_xyz(self) -> tuple[float, float, float]:
        """Goal marker centre (x, y, z) [m]."""
        return (*self.goal_xy, self.goal_z)

    def cell_of(self, xy: Any) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (ix, iy) containing the points ``xy`` [m], shape (..., 2) → two (...) int64 arrays.

        Raises:
            ValueError: if a point lies outside the tile (there is no terrain there, §1).
        """
        p = np.asarray(xy, np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (..., 2), got {p.shape}")
        ex, ey = self.extent
        outside = ~((p[..., 0] >= 0) & (p[..., 0] < ex) & (p[..., 1] >= 0) & (p[..., 1] < ey))
        if outside.any():
            raise ValueError(
                f"xy must lie inside the tile [0, {ex}) × [0, {ey}) m, got {p[outside][:3].tolist()}"
            )
        ix = np.minimum(np.floor(p[..., 0] / self.resolution).astype(np.int64), self.shape[1] - 1)
        iy = np.minimum(np.floor(p[..., 1] / self.resolution).astype(np.int64), self.shape[0] - 1)
        return ix, iy

    def height_at(self, xy: Any) -> np.ndarray:
        """Terrain height [m] of the column containing each point (§1), shape (...), float32."""
        ix, iy = self.cell_of(xy)
        return self.heights[iy, ix]

    # -- features ------------------------------------------------------------------------------
    def feature_shapes(self, name: str) -> list[Shape]:
        """The shapes of feature ``name`` (a record or a list of records in ``features``)."""
        if name not in self.features or name == "notes":
            shapes = sorted(k for k in self.features if k != "notes")
            raise KeyError(f"tile {self.family}/{self.seed} has no feature {name!r}; it has {shapes}")
        rec = self.features[name]
        return [shape_from_json(r) for r in (rec if isinstance(rec, list) else [rec])]

    def feature_mask(self, name: str) -> np.ndarray:
        """Cells whose centre lies in feature ``name``, shape (H, W), bool."""
        return shapes_mask(self.feature_shapes(name), self.extent, self.resolution)

    def describe(self) -> str:
        """One line: family, seed, resolution, spawn → goal."""
        sx, sy = self.spawn_xy
        gx, gy = self.goal_xy
        return (
            f"{self.family} seed {self.seed} at r = {self.resolution:g} m: spawn ({sx:.2f}, {sy:.2f}) → "
            f"goal ({gx:.2f}, {gy:.2f}), {math.hypot(gx - sx, gy - sy):.1f} m apart"
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class SolvedTile:
    """A tile with its feasibility, cost fields, cost-to-go φ and waypoint chain (§3–§5).

    Attributes:
        tile: The terrain instance.
        feasible: Feasible cells (§3), shape (H, W), bool.
        cost: Isotropic running cost a(x) ≥ 1 (§4), shape (H, W), float32; +inf on infeasible cells.
        slope: s(x) = sqrt(w_h)·∇h(x) (§4), shape (H, W, 2), float32 (x, y components).
        phi: Cost-to-go φ [m], shape (H, W), float32; +inf where unreachable.
        chain: Waypoint chain from x0* to the goal (§5).
        phi_spawn: φ(x0*) [m] (the normaliser of the progress reward, §9), finite.
        sweeps: Jacobi sweeps the solver ran.
        residual: Final max |Δφ| [m].
    """

    tile: Tile
    feasible: np.ndarray
    cost: np.ndarray
    slope: np.ndarray
    phi: np.ndarray
    chain: Chain
    phi_spawn: float
    sweeps: int
    residual: float

    def __post_init__(self) -> None:
        for name in ("feasible", "cost", "slope", "phi"):
            getattr(self, name).flags.writeable = False

    def phi_at(self, xy: Any) -> np.ndarray:
        """φ [m] of the cells containing the points ``xy`` [m], shape (..., 2) → (...), float32."""
        ix, iy = self.tile.cell_of(xy)
        return self.phi[iy, ix]
