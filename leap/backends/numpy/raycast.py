"""Reference raycaster: exact first hits of rays on the column solid, plus the goal bit (SPEC §1, §7).

Read this module next to ``docs/spec.md`` §1 (column model) and §7 (raycast), and
``docs/raycast.md`` (decisions and measurements).

**The solid.** A tile's heights ``h[iy, ix]`` [m] at resolution r define the closed solid

    S = ⋃ cells [ix·r, (ix+1)·r] × [iy·r, (iy+1)·r] × (−∞, h[iy, ix]]            (§1)

with the tile's corner at the world origin and nothing outside the tile's xy rectangle
[0, W·r] × [0, H·r]. The spec's cells are half-open; the ray only needs the closure (the first
point of S along a ray is an infimum, attained on the closure), so a column's walls, its top and
the tile border all belong to S, and so does a point with z = h exactly.

**The range.** For the ray x(t) = o + t·d, t ≥ 0, the range is the smallest t ≤ max_range with
x(t) ∈ S; +inf if there is none; 0 if the origin is already in S (z ≤ h of the origin's cell).
``d = rotations[n] @ directions[p]`` is used as given (unit within the API's 5e-5 check), so the
hit point is exactly ``o + t·d``, the point the belief maps back-project.

**The algorithm** (Amanatides & Woo 1987, "A fast voxel traversal algorithm", in 2D). The ray's
xy projection is clipped to the tile rectangle (a slab test), then walked cell by cell in the
order it crosses the grid lines x = k·r and y = k·r. In a visited cell, over the ray's parameter
interval [t0, t1] inside that cell, the ray's height z(t) = o_z + t·d_z is linear, so:

* z(t0) ≤ h  → hit at t0: a wall between columns, the tile border wall, or (t0 = 0) the origin's
  own column;
* else, if the ray descends and z(t1) ≤ h → hit where z(t) = h, on the column top;
* else the ray passes over the cell; step into the neighbour across the line crossed first
  (at equal crossing times — a grid corner — y first, then x). A wall exactly at max_range still
  counts (t ≤ max_range).

The walk starts in the cell holding the point where the ray enters the tile (the origin's cell,
⌊x/r⌋, ⌊y/r⌋, when the origin is over the tile; clamped to the tile at its far borders x = W·r,
y = H·r). Vertical rays (d_x = d_y = 0) visit one cell; axis-parallel rays never cross the other family of
lines (their crossing times are +inf). Everything is float64; ranges are returned as float32.

**Acceleration** (§7, conservative). A coarse grid holds the maximum height of each B × B block of
cells (``build_accel``). Before a cell is visited, the ray's segment through the rest of its block
is tested: z is linear along it, so if z > block max at both ends, no cell of the block can be
hit on that segment and the walk jumps to the first cell after the block. All crossing times are
computed by one formula (``_line_time``) from integer grid lines, never accumulated, and the cell
the walk re-enters after a jump follows the walk's own tie rule, so the accelerated walk tests
every cell the plain walk could have hit, with the same numbers, and returns bit-identical output
(``use_accel=False`` runs the plain walk).

**The goal bit** (§7). The goal sphere (centre c, radius ρ; ρ = 0 means no sphere) is a marker,
not terrain: ranges never include it. Its entry parameter t_s is the smallest t ≥ 0 with
|x(t) − c| ≤ ρ (0 if the origin is inside or on it). The bit is set when t_s ≤ max_range and
t_s < terrain range (a miss counts as +inf); a tie goes to the terrain, so a ray whose origin is
inside S never sets the bit.

The implementation is vectorised over all rays of all environments: the walk is a loop over DDA
steps in which every still-active ray takes one step (a cell or a skipped block), and rays that
finish are compacted out.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np

from leap.backends.accel import max_pool

__all__ = ["COARSE_BLOCK", "build_accel", "raycast", "sphere_entry", "terrain_ranges"]

COARSE_BLOCK: Final = 16
"""Side B [cells] of a coarse max-pooled block (16 × 16 cells = 0.4 m at r = 0.025 m).

Chosen by measurement on the five terrain families at 640 × 400 (docs/raycast.md): B = 16 was
the fastest of 4, 8, 12, 16, 24, 32 overall. Smaller blocks skip less per jump; larger blocks
hold taller maxima, so rays running low over the terrain can skip them less often."""


# ------------------------------------------------------------------------------------------------
# Acceleration maps
# ------------------------------------------------------------------------------------------------
def build_accel(heights: np.ndarray, resolution: float, *, block: int = COARSE_BLOCK) -> dict[str, Any]:
    """Coarse max-pooled height grid of every tile (§7 acceleration, conservative).

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        resolution: Cell size r [m] (unused by the max pool; part of the backend's signature).
        block: Block side B [cells], ≥ 1.

    Returns:
        ``{"coarse_max": (T, ceil(H/B), ceil(W/B)) float32, "coarse_block": B}``, where
        ``coarse_max[t, by, bx]`` is the maximum of ``heights[t]`` over cells
        ``iy ∈ [by·B, (by+1)·B)``, ``ix ∈ [bx·B, (bx+1)·B)`` (blocks at the far border are partial).
    """
    del resolution
    return {"coarse_max": max_pool(heights, block), "coarse_block": int(block)}


# ------------------------------------------------------------------------------------------------
# The operation
# ------------------------------------------------------------------------------------------------
def raycast(
    heights: np.ndarray,
    accel: dict[str, Any],
    resolution: float,
    tile: np.ndarray,
    origins: np.ndarray,
    rotations: np.ndarray,
    directions: np.ndarray,
    goals: np.ndarray,
    max_range: float,
    *,
    use_accel: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Ranges to the column solid S and goal-sphere bits for every camera ray (§7).

    Arguments are assumed valid (``leap.api.Backend.raycast`` checks them). Ray p of environment
    n starts at ``origins[n]`` with world direction ``rotations[n] @ directions[p]``.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        accel: Output of :func:`build_accel` for ``heights``.
        resolution: Cell size r [m].
        tile: Tile index of each environment, shape (N,), int32/int64, in [0, T).
        origins: Ray origins in the world frame [m], shape (N, 3), float32.
        rotations: Camera-to-world rotations, shape (N, 3, 3), float32.
        directions: Unit ray directions in the camera frame, shape (P, 3), float32.
        goals: Goal sphere centre xyz and radius [m], shape (N, 4), float32; radius 0 = none.
        max_range: Range clip [m], > 0.
        use_accel: Skip coarse blocks (True) or walk every cell (False); the output is identical.

    Returns:
        ``ranges`` [m], shape (N, P), float32: +inf if no hit within ``max_range``, 0 if the
        origin is inside S; ``goal_hit``, shape (N, P), bool.
    """
    n, p = origins.shape[0], directions.shape[0]
    o = np.repeat(origins.astype(np.float64), p, axis=0)  # (N·P, 3)
    d = np.einsum("nij,pj->npi", rotations.astype(np.float64), directions.astype(np.float64))
    d = d.reshape(n * p, 3)
    ray_tile = np.repeat(np.asarray(tile, np.int64), p)
    coarse = (accel["coarse_max"], int(accel["coarse_block"])) if use_accel else None

    t_terrain = terrain_ranges(heights, resolution, ray_tile, o, d, float(max_range), coarse=coarse)
    t_goal = sphere_entry(o, d, np.repeat(goals.astype(np.float64), p, axis=0))
    goal_hit = (t_goal <= max_range) & (t_goal < t_terrain)  # terrain wins ties
    return t_terrain.astype(np.float32).reshape(n, p), goal_hit.reshape(n, p)


# ------------------------------------------------------------------------------------------------
# Goal sphere
# ------------------------------------------------------------------------------------------------
def sphere_entry(o: np.ndarray, d: np.ndarray, spheres: np.ndarray) -> np.ndarray:
    """Smallest t ≥ 0 with |o + t·d − c| ≤ ρ, per ray (the goal marker, §7).

    Args:
        o: Ray origins [m], shape (M, 3), float64.
        d: Ray directions, shape (M, 3), float64, nonzero.
        spheres: Centre xyz and radius ρ [m] per ray, shape (M, 4), float64; ρ = 0 = no sphere.

    Returns:
        t_s [m], shape (M,), float64: 0 if the origin is inside or on the sphere, +inf if the
        ray misses it, it lies behind the origin, or ρ = 0.
    """
    oc = o - spheres[:, :3]
    radius = spheres[:, 3]
    # |oc + t d|² = ρ²  ⇔  a t² + 2 b t + c = 0
    a = np.einsum("mi,mi->m", d, d)
    b = np.einsum("mi,mi->m", d, oc)
    c = np.einsum("mi,mi->m", oc, oc) - radius * radius
    disc = b * b - a * c
    inside = c <= 0.0
    ahead = (b < 0.0) & (disc >= 0.0)  # outside (c > 0): both roots share the sign of −b
    with np.errstate(divide="ignore", invalid="ignore"):
        # Smaller root (−b − √disc)/a, written as c/(−b + √disc) (same value, no cancellation).
        t_near = c / (-b + np.sqrt(np.maximum(disc, 0.0)))
    t = np.where(inside, 0.0, np.where(ahead, t_near, np.inf))
    return np.where(radius > 0.0, t, np.inf)


# ------------------------------------------------------------------------------------------------
# Terrain: clipped 2D DDA over the column grid
# ------------------------------------------------------------------------------------------------
def _line_time(k: np.ndarray, r: float, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Parameter t where the ray o + t·d crosses grid line k (the plane x = k·r); ±inf/NaN-free.

    The one formula for every crossing time, so the plain and accelerated walks (and the tile
    clip) compare bit-identical numbers. ``k`` is an integer array; rays with d = 0 never cross
    (+inf).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (k * r - o) / d
    return np.where(d != 0.0, t, np.inf)


def _clip_axis(o: np.ndarray, d: np.ndarray, cells: int, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter interval [t_lo, t_hi] of the ray inside the slab 0 ≤ x ≤ cells·r of one axis."""
    first = np.where(d > 0.0, 0, cells)
    last = np.where(d > 0.0, cells, 0)
    inside = (o >= 0.0) & (o <= cells * r)  # only matters when d = 0
    t_lo = np.where(d != 0.0, _line_time(first, r, o, d), np.where(inside, -np.inf, np.inf))
    t_hi = np.where(d != 0.0, _line_time(last, r, o, d), np.where(inside, np.inf, -np.inf))
    return t_lo, t_hi


def _reenter(
    i: np.ndarray,
    current: np.ndarray,
    t: np.ndarray,
    o: np.ndarray,
    d: np.ndarray,
    r: float,
    *,
    crossed_if_equal: bool,
) -> np.ndarray:
    """Cell index along one axis that the plain walk occupies just after parameter t.

    ``i`` is a first guess (floor of the position, possibly one off from rounding); ``current``
    is the index before the jump. A line whose crossing time equals t counts as crossed when
    ``crossed_if_equal`` (the walk's tie rule: at equal times it steps y before x). The walk only
    moves forward, so the result is never behind ``current`` (this matters when the walk started
    on a grid line, e.g. entering the tile through a grid corner), and equals it where d = 0. The
    result may lie outside the tile (the walk then ends).
    """
    step = np.sign(d).astype(np.int64)
    exit_t = _line_time(i + (d > 0.0), r, o, d)
    ahead = (exit_t <= t) if crossed_if_equal else (exit_t < t)
    i = i + np.where(ahead, step, 0)
    entry_t = _line_time(i + (d < 0.0), r, o, d)
    behind = (entry_t > t) if crossed_if_equal else (entry_t >= t)
    i = i - np.where(behind, step, 0)
    return np.where(step > 0, np.maximum(i, current), np.where(step < 0, np.minimum(i, current), current))


def terrain_ranges(
    heights: np.ndarray,
    resolution: float,
    ray_tile: np.ndarray,
    o: np.ndarray,
    d: np.ndarray,
    max_range: float,
    *,
    coarse: tuple[np.ndarray, int] | None = None,
) -> np.ndarray:
    """Range of each ray to the column solid S of its tile (§1, §7), by the clipped 2D DDA.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32.
        resolution: Cell size r [m].
        ray_tile: Tile index per ray, shape (M,), int64.
        o: Ray origins [m], shape (M, 3), float64.
        d: Ray directions, shape (M, 3), float64.
        max_range: Range clip [m].
        coarse: ``(coarse_max, B)`` from :func:`build_accel` to skip blocks, or ``None``.

    Returns:
        Range t [m], shape (M,), float64: +inf for no hit with t ≤ max_range, 0 if o ∈ S.
    """
    r = float(resolution)
    _, n_rows, n_cols = heights.shape
    h_flat = heights.reshape(-1)
    ranges = np.full(o.shape[0], np.inf)

    # 1. Clip the xy projection to the tile rectangle [0, W·r] × [0, H·r] and to [0, max_range].
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    tx_lo, tx_hi = _clip_axis(ox, dx, n_cols, r)
    ty_lo, ty_hi = _clip_axis(oy, dy, n_rows, r)
    t_enter = np.maximum(0.0, np.maximum(tx_lo, ty_lo))
    t_exit = np.minimum(max_range, np.minimum(tx_hi, ty_hi))
    live = np.flatnonzero(t_enter <= t_exit)

    # 2. Walk state of the live rays, compacted as they finish. The start cell contains the entry
    #    point (the origin's cell when the origin is over the tile).
    ray = {
        "id": live,
        "tile": ray_tile[live],
        "ox": ox[live],
        "oy": oy[live],
        "oz": oz[live],
        "dx": dx[live],
        "dy": dy[live],
        "dz": dz[live],
        "t_exit": t_exit[live],
        "t0": t_enter[live],  # parameter where the ray enters the current cell
    }
    t0 = ray["t0"]
    ray["ix"] = np.clip(np.floor((ray["ox"] + t0 * ray["dx"]) / r), 0, n_cols - 1).astype(np.int64)
    ray["iy"] = np.clip(np.floor((ray["oy"] + t0 * ray["dy"]) / r), 0, n_rows - 1).astype(np.int64)

    # Each step moves a ray monotonically by ≥ 1 cell along x or y, so W + H + 1 steps suffice.
    for _ in range(n_cols + n_rows + 2):
        if ray["id"].size == 0:
            break
        ray, finished_t = _step(ray, h_flat, n_rows, n_cols, r, coarse)
        ids, t_hit = finished_t
        ranges[ids] = t_hit
    else:  # pragma: no cover - a walk that does not terminate is a bug, never silently wrong
        raise RuntimeError("raycast DDA did not terminate within W + H + 2 steps")
    return ranges


def _outside(ix: np.ndarray, iy: np.ndarray, n_rows: int, n_cols: int) -> np.ndarray:
    """True where cell (ix, iy) is not a cell of the H × W tile."""
    return (ix < 0) | (ix >= n_cols) | (iy < 0) | (iy >= n_rows)


def _step(
    ray: dict[str, np.ndarray],
    h_flat: np.ndarray,
    n_rows: int,
    n_cols: int,
    r: float,
    coarse: tuple[np.ndarray, int] | None,
) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """One DDA step of every live ray: skip its block, or test its cell and move to the next.

    Returns the live rays after the step and ``(ids, t)`` of the rays that finished in it
    (t = hit parameter, or +inf when the ray left the tile or reached max_range).
    """
    ox, oy, oz, dx, dy, dz = (ray[k] for k in ("ox", "oy", "oz", "dx", "dy", "dz"))
    ix, iy, t0, t_exit = ray["ix"], ray["iy"], ray["t0"], ray["t_exit"]

    # Crossing times of the current cell's exit lines (x = (ix+1)·r going +x, x = ix·r going −x).
    tx1 = _line_time(ix + (dx > 0.0), r, ox, dx)
    ty1 = _line_time(iy + (dy > 0.0), r, oy, dy)
    t_line = np.minimum(tx1, ty1)  # where the ray leaves the cell into its neighbour
    t1 = np.minimum(t_line, t_exit)
    x_first = tx1 < ty1  # tie rule: at equal times the walk steps y first

    # -- fine test of the cell over [t0, t1] -------------------------------------------------
    h = h_flat[(ray["tile"] * n_rows + iy) * n_cols + ix].astype(np.float64)
    z0 = oz + t0 * dz
    z1 = oz + t1 * dz
    wall = z0 <= h  # entering below the column top: a wall (or the origin's column at t0 = 0)
    top = ~wall & (dz < 0.0) & (z1 <= h)  # descending through the top inside the cell
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = np.clip((h - oz) / dz, t0, t1)
    hit = wall | top
    t_hit = np.where(wall, t0, t_top)
    finish_t = np.where(hit, t_hit, np.inf)
    new_ix = np.where(x_first, ix + np.sign(dx).astype(np.int64), ix)
    new_iy = np.where(x_first, iy, iy + np.sign(dy).astype(np.int64))
    new_t0 = t_line
    # The neighbour is visited if the ray enters it within range (t_line ≤ t_exit: a wall exactly
    # at max_range still counts) and it is a cell of the tile.
    done = hit | (t_line > t_exit) | _outside(new_ix, new_iy, n_rows, n_cols)

    # -- coarse skip: the ray stays above the block's max over [t0, block exit] ----------------
    if coarse is not None:
        coarse_max, b = coarse
        n_brows, n_bcols = coarse_max.shape[1:]
        bx, by = ix // b, iy // b
        tbx = _line_time(np.where(dx > 0.0, np.minimum((bx + 1) * b, n_cols), bx * b), r, ox, dx)
        tby = _line_time(np.where(dy > 0.0, np.minimum((by + 1) * b, n_rows), by * b), r, oy, dy)
        tb_line = np.minimum(tbx, tby)
        tb1 = np.minimum(tb_line, t_exit)
        block_max = coarse_max.reshape(-1)[(ray["tile"] * n_brows + by) * n_bcols + bx].astype(np.float64)
        skip = np.minimum(z0, oz + tb1 * dz) > block_max  # z is linear: its min is at an end
        if skip.any():
            bx_first = tbx < tby
            # Re-entry cell after the block: exact along the crossed axis; along the other one the
            # cell holding the exit point, under the walk's tie rule (y is crossed first at ties).
            jx = np.where(dx > 0.0, (bx + 1) * b, bx * b - 1)
            jy = np.where(dy > 0.0, (by + 1) * b, by * b - 1)
            # (tb1 = tb_line wherever the walk goes on; tb1 stays finite for vertical rays.)
            gx = np.floor((ox + tb1 * dx) / r).astype(np.int64)
            gy = np.floor((oy + tb1 * dy) / r).astype(np.int64)
            skip_ix = np.where(bx_first, jx, _reenter(gx, ix, tb1, ox, dx, r, crossed_if_equal=False))
            skip_iy = np.where(bx_first, _reenter(gy, iy, tb1, oy, dy, r, crossed_if_equal=True), jy)
            skip_done = (tb_line > t_exit) | _outside(skip_ix, skip_iy, n_rows, n_cols)
            done = np.where(skip, skip_done, done)
            finish_t = np.where(skip, np.inf, finish_t)
            new_ix = np.where(skip, skip_ix, new_ix)
            new_iy = np.where(skip, skip_iy, new_iy)
            new_t0 = np.where(skip, tb_line, new_t0)

    finished = (ray["id"][done], finish_t[done])
    keep = ~done
    ray = {k: v[keep] for k, v in ray.items()}
    ray["ix"], ray["iy"], ray["t0"] = new_ix[keep], new_iy[keep], new_t0[keep]
    return ray, finished
