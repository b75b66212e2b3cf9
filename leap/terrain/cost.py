"""Feasibility and the running-cost fields of the cost-to-go (SPEC §3, §4), one tile at a time.

All functions take single-tile (H, W) arrays indexed ``h[iy, ix]``; cell (ix, iy) has its centre
at ((ix + ½)·r, (iy + ½)·r) (§1). The pipeline from a heightmap to the inputs of
``Backend.eikonal_solve`` is::

    untraversable(h)           3×3 height range > Δh_max                     (§3)
    feasible_mask(h)           not (untraversable ⊕ disk of radius 0.15 m)   (§3)
    clearance(feasible)        exact EDT to the nearest infeasible centre    (§4)
    cost_fields(h, feasible)   a = 1 + w_c·max(0, δ − d_c)², s = sqrt(w_h)·∇h (§4)
    goal_mask_for(shape, xy)   the cell containing the goal

Boundary conventions (also in ``docs/eikonal.md``):

* ``untraversable`` clips the 3×3 neighbourhood to the tile (a border cell looks at its
  in-tile neighbours only): the outside is not terrain (§1), and its infeasibility is imposed
  by the dilation instead.
* ``feasible_mask`` treats every cell outside the tile as untraversable (§3), so the band of cells
  whose centres lie within 0.15 m of an outside cell centre is infeasible (6 cells at r = 0.025 m,
  1 cell at r = 0.1 m).
* ``clearance`` measures the distance to the nearest infeasible cell centre *including* the
  cells outside the tile, consistently with ``feasible_mask``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from leap import constants as C
from leap._arrays import to_float

__all__ = ["clearance", "cost_fields", "disk_offsets", "feasible_mask", "goal_mask_for", "untraversable"]

_DISK_RTOL = 1e-9
"""Relative slack on "within the radius": 0.15/0.025 is 5.999999999999999 in floating point."""


def _check_heights(heights: np.ndarray) -> np.ndarray:
    h = np.asarray(heights)
    if h.ndim != 2 or min(h.shape) < 1:
        raise ValueError(f"heights must have shape (H, W) with H, W ≥ 1, got {h.shape}")
    if not np.issubdtype(h.dtype, np.floating):
        raise TypeError(f"heights must be a float array [m], got dtype {h.dtype}")
    if not np.isfinite(h).all():
        raise ValueError("heights must be finite")
    return h


def _check_mask(name: str, mask: np.ndarray, shape: tuple[int, ...] | None = None) -> np.ndarray:
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise TypeError(f"{name} must be a bool array, got dtype {m.dtype}")
    if m.ndim != 2 or (shape is not None and m.shape != shape):
        want = "(H, W)" if shape is None else str(shape)
        raise ValueError(f"{name} must have shape {want}, got {m.shape}")
    return m


def _check_positive(name: str, value: float) -> float:
    value = to_float(name, value)
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def _check_nonneg(name: str, value: float) -> float:
    value = to_float(name, value)
    if not (value >= 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number ≥ 0, got {value}")
    return value


def disk_offsets(radius: float, resolution: float) -> np.ndarray:
    """The dilation footprint: cell offsets whose centres lie within ``radius`` of the centre.

    Args:
        radius: Disk radius [m], ≥ 0.
        resolution: Cell size r [m], > 0.

    Returns:
        Footprint, shape (2n + 1, 2n + 1), bool, n = floor(radius/r); True where
        (i² + j²)·r² ≤ radius² (inclusive, with a 1e-9 relative slack for decimal resolutions).
    """
    rad = _check_nonneg("radius", radius) / _check_positive("resolution", resolution)
    n = math.floor(rad * (1 + _DISK_RTOL))
    j, i = np.mgrid[-n : n + 1, -n : n + 1]
    return (i * i + j * j) <= rad * rad * (1 + 2 * _DISK_RTOL)


def untraversable(heights: np.ndarray, *, dh_max: float = C.DH_MAX) -> np.ndarray:
    """Cells whose 3×3 height range exceeds Δh_max (§3).

    Args:
        heights: Terrain heights [m], shape (H, W), float, finite.
        dh_max: Largest traversable height range Δh_max [m], ≥ 0.

    Returns:
        Shape (H, W), bool; True where max − min of ``heights`` over the 3×3 neighbourhood
        (clipped to the tile) is > ``dh_max``. Both sides of a step higher than Δh_max are marked.
        The range is computed and compared in the dtype of ``heights`` (float32 heights against
        float32(dh_max)), so a step written as 0.4 in float32 is not above Δh_max = 0.4.
    """
    h = _check_heights(heights)
    dh_max = _check_nonneg("dh_max", dh_max)
    # mode="nearest" repeats border values, which for max/min is the same as clipping to the tile.
    hmax = ndimage.maximum_filter(h, size=3, mode="nearest")
    hmin = ndimage.minimum_filter(h, size=3, mode="nearest")
    return (hmax - hmin) > h.dtype.type(dh_max)


def feasible_mask(
    heights: np.ndarray, *, resolution: float, dh_max: float = C.DH_MAX, radius: float = C.FOOTPRINT_RADIUS
) -> np.ndarray:
    """Cells the body centre may occupy: not within the footprint radius of untraversable (§3).

    Args:
        heights: Terrain heights [m], shape (H, W), float, finite.
        resolution: Cell size r [m], > 0.
        dh_max: Largest traversable 3×3 height range [m].
        radius: Footprint radius [m], ≥ 0; the untraversable mask (and the outside of the tile) is
            dilated by the disk of cells whose centres lie within it.

    Returns:
        Shape (H, W), bool; True = feasible.
    """
    blocked = untraversable(heights, dh_max=dh_max)
    disk = disk_offsets(radius, resolution)
    n = disk.shape[0] // 2
    # Cells outside the tile are untraversable: pad with True by the disk radius, dilate, crop.
    padded = np.pad(blocked, n + 1, constant_values=True)
    dilated = ndimage.binary_dilation(padded, structure=disk)
    return ~dilated[n + 1 : -(n + 1), n + 1 : -(n + 1)]


def clearance(feasible: np.ndarray, *, resolution: float) -> np.ndarray:
    """Exact Euclidean distance from each cell centre to the nearest infeasible cell centre (§4).

    The cells outside the tile count as infeasible (as in :func:`feasible_mask`).

    Args:
        feasible: Feasible cells, shape (H, W), bool.
        resolution: Cell size r [m], > 0.

    Returns:
        d_c [m], shape (H, W), float32; 0 on infeasible cells.
    """
    feasible = _check_mask("feasible", feasible)
    r = _check_positive("resolution", resolution)
    # One ring of infeasible cells holds the nearest outside centre of every in-tile cell.
    padded = np.pad(feasible, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(padded, sampling=r)
    return dist[1:-1, 1:-1].astype(np.float32)


def _gradient_axis(h: np.ndarray, ok: np.ndarray, axis: int, r: float) -> np.ndarray:
    """∂h along one array axis by differences over feasible neighbours (§4).

    Central (h₊ − h₋)/2r where both neighbours are feasible, one-sided (h₊ − h)/r or (h − h₋)/r
    where only one is, 0 where neither is (or the neighbour lies outside the tile).
    """
    hp = np.pad(h, [(1, 1) if a == axis else (0, 0) for a in range(2)], mode="edge")
    okp = np.pad(ok, [(1, 1) if a == axis else (0, 0) for a in range(2)], constant_values=False)
    n = h.shape[axis]
    take = lambda x, lo: np.take(x, np.arange(lo, lo + n), axis=axis)  # noqa: E731
    h_minus, h_plus = take(hp, 0), take(hp, 2)
    ok_minus, ok_plus = take(okp, 0), take(okp, 2)
    return np.select(
        [ok_minus & ok_plus, ok_plus, ok_minus],
        [(h_plus - h_minus) / (2 * r), (h_plus - h) / r, (h - h_minus) / r],
        default=0.0,
    )


def cost_fields(
    heights: np.ndarray,
    feasible: np.ndarray,
    *,
    resolution: float,
    w_h: float = C.W_H,
    w_c: float = C.W_C,
    delta: float = C.CLEARANCE_CUTOFF,
) -> tuple[np.ndarray, np.ndarray]:
    """The isotropic cost a(x) and the slope vector s(x) of c(x, d) = a(x) + (s(x)·d)² (§4).

    Args:
        heights: Terrain heights [m], shape (H, W), float, finite.
        feasible: Feasible cells, shape (H, W), bool (from :func:`feasible_mask`).
        resolution: Cell size r [m], > 0.
        w_h: Slope weight w_h ≥ 0.
        w_c: Clearance weight w_c ≥ 0.
        delta: Clearance cut-off δ [m], ≥ 0.

    Returns:
        ``cost`` — a = 1 + w_c·max(0, δ − d_c)², shape (H, W), float32, +inf on infeasible cells;
        ``slope`` — s = sqrt(w_h)·∇h, shape (H, W, 2), float32, (x, y) components, with ∇h by
        central differences over feasible neighbours (one-sided where a neighbour is infeasible or
        outside the tile, 0 where both are), and 0 on infeasible cells.
    """
    h = _check_heights(heights).astype(np.float64)
    feasible = _check_mask("feasible", feasible, h.shape)
    r = _check_positive("resolution", resolution)
    w_h, w_c, delta = _check_nonneg("w_h", w_h), _check_nonneg("w_c", w_c), _check_nonneg("delta", delta)

    d_c = clearance(feasible, resolution=r).astype(np.float64)
    a = 1.0 + w_c * np.maximum(0.0, delta - d_c) ** 2
    cost = np.where(feasible, a, np.inf).astype(np.float32)

    grad_x = _gradient_axis(h, feasible, axis=1, r=r)  # ∂h/∂x along ix
    grad_y = _gradient_axis(h, feasible, axis=0, r=r)  # ∂h/∂y along iy
    slope = math.sqrt(w_h) * np.stack([grad_x, grad_y], axis=-1)
    slope[~feasible] = 0.0
    return cost, slope.astype(np.float32)


def goal_mask_for(shape: tuple[int, int], goal_xy, *, resolution: float) -> np.ndarray:
    """The goal mask of φ: the single cell containing ``goal_xy``.

    Args:
        shape: Tile shape (H, W).
        goal_xy: Goal position (x, y) in the world frame [m], inside the tile.
        resolution: Cell size r [m], > 0.

    Returns:
        Shape (H, W), bool, True at cell (floor(x/r), floor(y/r)) only, computed in float64 as
        everywhere in leap (so a point on a cell boundary goes to the upper cell only when x/r is
        exact: 0.2/0.1 = 2 → cell 2, but 0.3/0.1 = 2.9999999999999996 → cell 2).
    """
    r = _check_positive("resolution", resolution)
    if (
        len(shape) != 2
        or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) for s in shape)
        or min(shape) < 1
    ):
        raise ValueError(f"shape must be (H, W) with integers H, W ≥ 1, got {tuple(shape)}")
    h, w = int(shape[0]), int(shape[1])
    xy = np.asarray(goal_xy, np.float64)
    if xy.shape != (2,) or not np.isfinite(xy).all():
        raise ValueError(f"goal_xy must be a finite (x, y) pair [m], got {goal_xy!r}")
    ix, iy = math.floor(xy[0] / r), math.floor(xy[1] / r)
    if not (0 <= ix < w and 0 <= iy < h):
        raise ValueError(f"goal_xy {tuple(xy.tolist())} lies outside the tile [0, {w * r}) × [0, {h * r}) m")
    mask = np.zeros((h, w), bool)
    mask[iy, ix] = True
    return mask
