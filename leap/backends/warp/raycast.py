"""Warp raycaster: exact first hits on the column solid S, batched over (env, ray) (SPEC §1, §7).

Same function as the NumPy reference (``leap/backends/numpy/raycast.py``): the range is the
smallest t ∈ [0, max_range] with o + t·d in the closed solid S (0 when the origin is in S, +inf
when there is none), and the goal bit is set when the sphere's entry parameter t_s ≤ max_range and
t_s < range (terrain wins ties; t_s = 0 when the origin is inside the sphere).

**One thread per ray.** The launch is 2D over (N, P); Warp linearises it with p fastest, so the
threads of a warp share one environment (broadcast loads of its origin, rotation, goal and tile)
and read consecutive camera directions. A thread keeps its whole walk in registers.

**The walk** is the 2D Amanatides–Woo DDA of the reference, in float32 and in *cell units
relative to the tile* (position p = o/r, so grid line k is at p = k): every crossing time is
recomputed from its integer grid line, t = (k − p)·(1/d), never accumulated, so the error of t
stays at float32 rounding of a ≤ W + H cell coordinate (≈ 1e-6 m at r = 0.025 m), independent of
the number of steps. Ties (a ray through a cell corner) step y first, as in the reference.

**Acceleration (conservative, §7)** — a max-mipmap of two levels over the cells, built once per
scene on the scene's device (compact float32 arrays, ~7 % of the heights):

* ``coarse`` — max of each B × B block of cells, shape (T, ceil(H/B), ceil(W/B));
* ``coarse2`` — max of each R × R group of blocks, shape (T, ceil(H/(B·R)), ceil(W/(B·R)));
* ``tile_max`` — the maximum of each tile, shape (T,).

The walk is one loop over a three-level state (group, block or cell), which keeps divergence
low on a GPU. At a node of level ≥ 1 it tests the ray's segment through the node: z is linear,
so if z > the node's max at both ends no cell inside can be hit and the node is skipped with
one step; otherwise it descends one level at the ray's position. After each step it climbs back
while the step crossed into a new parent node. A ray that climbs (d_z ≥ 0) above ``tile_max``
stops at once (the sky half of a level camera costs one iteration). B and R are powers of two,
so node indices move between levels by shifts and masks (no integer division in the loop).
B = R = 4 was chosen by
measuring the walk's iterations per ray on camera rays over a 640 × 400 tile
(``docs/backend-warp.md``); every choice returns bit-identical output.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import warp as wp

from leap._arrays import is_torch
from leap.backends.warp import runtime as rt

# Forward kernels only: no adjoints are generated or compiled (halves compile time and code size).
wp.set_module_options({"enable_backward": False})

__all__ = ["COARSE_BLOCK", "GROUP_RATIO", "build_accel", "raycast"]

COARSE_BLOCK: Final = 4
"""Side B [cells] of a max-pooled block (0.1 m at r = 0.025 m); measured, see docs/backend-warp.md."""
GROUP_RATIO: Final = 4
"""Blocks per side R of a group, the second max-pooled level (B·R = 16 cells = 0.4 m); measured."""

_TINY = wp.constant(1.0e-30)
"""|d| [cells/m] below which an axis is treated as never crossed (crossing times ±1e30 per cell)."""


# ------------------------------------------------------------------------------------------------
# Acceleration maps
# ------------------------------------------------------------------------------------------------
@wp.kernel
def _coarse_max_kernel(
    heights: wp.array3d(dtype=wp.float32), block: int, coarse: wp.array3d(dtype=wp.float32)
):
    """coarse[t, by, bx] = max of heights[t] over the (possibly partial) block (by, bx)."""
    t, by, bx = wp.tid()
    n_rows = heights.shape[1]
    n_cols = heights.shape[2]
    y1 = wp.min((by + 1) * block, n_rows)
    x1 = wp.min((bx + 1) * block, n_cols)
    m = heights[t, by * block, bx * block]
    for iy in range(by * block, y1):
        for ix in range(bx * block, x1):
            m = wp.max(m, heights[t, iy, ix])
    coarse[t, by, bx] = m


@wp.kernel
def _tile_max_kernel(coarse: wp.array3d(dtype=wp.float32), tile_max: wp.array(dtype=wp.float32)):
    """tile_max[t] = max of coarse[t] (= max of the tile's heights)."""
    t = wp.tid()
    m = coarse[t, 0, 0]
    for by in range(coarse.shape[1]):
        for bx in range(coarse.shape[2]):
            m = wp.max(m, coarse[t, by, bx])
    tile_max[t] = m


def build_accel(heights: Any, *, block: int = COARSE_BLOCK, ratio: int = GROUP_RATIO) -> dict[str, Any]:
    """Acceleration maps of every tile, built on the heights' device (§7, conservative).

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32 (NumPy array or torch tensor),
            T, H, W ≥ 1.
        block: Block side B [cells], a power of two (1 disables all skipping: every cell is walked).
        ratio: Blocks per group side R, a power of two (1 disables the group level).

    Returns:
        ``{"heights": wp.array (T, H, W) view of heights, "coarse": wp.array (T, Hb, Wb),
        "coarse2": wp.array (T, Hg, Wg), "tile_max": wp.array (T,), "block": B, "ratio": R}`` with
        Hb = ceil(H/B), Wb = ceil(W/B), Hg = ceil(Hb/R), Wg = ceil(Wb/R) (max over the group's blocks).
    """
    block, ratio = int(block), int(ratio)
    if block < 1 or ratio < 1 or block & (block - 1) or ratio & (ratio - 1):
        raise ValueError(
            f"block and ratio must be powers of two ≥ 1 (the walk shifts by their log2), "
            f"got block={block}, ratio={ratio}"
        )
    device = rt.device_of(heights)
    if is_torch(heights):
        heights = heights.contiguous()
    else:
        heights = np.ascontiguousarray(heights)
    t, h, w = (int(s) for s in heights.shape)
    hb, wb = -(-h // block), -(-w // block)
    hg, wg = -(-hb // ratio), -(-wb // ratio)
    with rt.stream_scope(heights):
        h_wp = rt.wrap(heights, wp.float32, device)
        coarse = wp.empty((t, hb, wb), dtype=wp.float32, device=device)
        coarse2 = wp.empty((t, hg, wg), dtype=wp.float32, device=device)
        tile_max = wp.empty((t,), dtype=wp.float32, device=device)
        rt.launch(_coarse_max_kernel, (t, hb, wb), [h_wp, block, coarse], device)
        rt.launch(_coarse_max_kernel, (t, hg, wg), [coarse, ratio, coarse2], device)
        rt.launch(_tile_max_kernel, t, [coarse2, tile_max], device)
    # h_wp views `heights` without a copy (and keeps a reference to it): changing the scene's heights
    # in place afterwards would leave the maps stale — build a new scene instead.
    return {
        "heights": h_wp,
        "coarse": coarse,
        "coarse2": coarse2,
        "tile_max": tile_max,
        "block": block,
        "ratio": ratio,
    }


# ------------------------------------------------------------------------------------------------
# The kernel
# ------------------------------------------------------------------------------------------------
@wp.func
def _inv(d: float) -> float:
    """1/d, or ±1e30 for |d| < 1e-30, so that crossing times stay finite and ordered."""
    if wp.abs(d) < _TINY:
        if d < 0.0:
            return -1.0e30
        return 1.0e30
    return 1.0 / d


@wp.func
def _sphere_entry(o: wp.vec3, d: wp.vec3, c: wp.vec3, radius: float) -> float:
    """Smallest t ≥ 0 with |o + t·d − c| ≤ radius; 0 inside; +inf on a miss or for radius 0."""
    inf = float(wp.inf)
    if radius <= 0.0:
        return inf
    oc = o - c
    cc = wp.dot(oc, oc) - radius * radius
    if cc <= 0.0:
        return 0.0
    b = wp.dot(d, oc)
    if b >= 0.0:
        return inf  # outside and moving away
    q = oc - b * d  # closest approach vector (|d| = 1): disc = ρ² − |q|², stable when far away
    disc = radius * radius - wp.dot(q, q)
    if disc < 0.0:
        return inf
    return cc / (-b + wp.sqrt(disc))  # the smaller root, without cancellation


@wp.func
def _level_shift(level: int, block_log2: int, ratio_log2: int) -> int:
    """log2 of the side [cells] of a node of the walk's level: 0, log2 B or log2 (B·R)."""
    if level == 0:
        return 0
    if level == 1:
        return block_log2
    return block_log2 + ratio_log2


@wp.kernel
def _raycast_kernel(
    heights: wp.array3d(dtype=wp.float32),
    coarse: wp.array3d(dtype=wp.float32),
    coarse2: wp.array3d(dtype=wp.float32),
    tile_max: wp.array(dtype=wp.float32),
    block_log2: int,
    ratio_log2: int,
    inv_res: float,
    max_iter: int,
    tile: wp.array(dtype=wp.int32),
    origins: wp.array2d(dtype=wp.float32),
    rotations: wp.array3d(dtype=wp.float32),
    directions: wp.array2d(dtype=wp.float32),
    goals: wp.array2d(dtype=wp.float32),
    max_range: float,
    ranges: wp.array2d(dtype=wp.float32),
    goal_hit: wp.array2d(dtype=wp.uint8),
    iterations: wp.array2d(dtype=wp.int32),
):
    n, p = wp.tid()
    ti = tile[n]
    n_rows = heights.shape[1]
    n_cols = heights.shape[2]
    inf = float(wp.inf)

    # World direction d = R · d_cam (camera-to-world rotation of environment n).
    dc = wp.vec3(directions[p, 0], directions[p, 1], directions[p, 2])
    dx = rotations[n, 0, 0] * dc[0] + rotations[n, 0, 1] * dc[1] + rotations[n, 0, 2] * dc[2]
    dy = rotations[n, 1, 0] * dc[0] + rotations[n, 1, 1] * dc[1] + rotations[n, 1, 2] * dc[2]
    dz = rotations[n, 2, 0] * dc[0] + rotations[n, 2, 1] * dc[1] + rotations[n, 2, 2] * dc[2]
    ox = origins[n, 0]
    oy = origins[n, 1]
    oz = origins[n, 2]

    # Cell units relative to the tile corner: grid line k is at px = k.
    px = ox * inv_res
    py = oy * inv_res
    ivx = _inv(dx * inv_res)  # dt per cell along x [m/cell], signed
    ivy = _inv(dy * inv_res)
    sx = 1
    if ivx < 0.0:
        sx = -1
    sy = 1
    if ivy < 0.0:
        sy = -1

    # Clip to the tile rectangle [0, W] × [0, H] (cells) and to [0, max_range].
    tx0 = (0.0 - px) * ivx
    tx1 = (float(n_cols) - px) * ivx
    ty0 = (0.0 - py) * ivy
    ty1 = (float(n_rows) - py) * ivy
    t_enter = wp.max(0.0, wp.max(wp.min(tx0, tx1), wp.min(ty0, ty1)))
    t_exit = wp.min(max_range, wp.min(wp.max(tx0, tx1), wp.max(ty0, ty1)))

    result = inf
    t_in = t_enter
    n_iter = int(0)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
    hmax = tile_max[ti]
    live = t_enter <= t_exit
    if live and dz >= 0.0 and oz + t_enter * dz > hmax:
        live = False  # climbing above the highest column: no hit

    if live:
        # Levels: 0 = cells, 1 = blocks of B cells, 2 = groups of R blocks (B·R cells).
        top = int(0)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
        if block_log2 > 0:
            top = 1
            if ratio_log2 > 0:
                top = 2
        fx = wp.clamp(int(wp.floor(px + t_enter * dx * inv_res)), 0, n_cols - 1)
        fy = wp.clamp(int(wp.floor(py + t_enter * dy * inv_res)), 0, n_rows - 1)
        # (fx, fy) hold the ray's cell at t_in while fine_valid is 1.
        fine_valid = int(1)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
        level = top
        shift = _level_shift(level, block_log2, ratio_log2)  # node side = 2^shift cells
        cx = fx >> shift
        cy = fy >> shift
        for _it in range(max_iter):
            n_iter += 1
            # Cell range [x0, x1) × [y0, y1) of the current node, and its max height.
            x0 = cx << shift
            y0 = cy << shift
            x1 = wp.min(x0 + (1 << shift), n_cols)
            y1 = wp.min(y0 + (1 << shift), n_rows)
            hv = float(0.0)  # noqa: UP018 (a mutable Warp variable, not a constant)
            if level == 0:
                hv = heights[ti, cy, cx]
            elif level == 1:
                hv = coarse[ti, cy, cx]
            else:
                hv = coarse2[ti, cy, cx]
            kx = x0
            if sx > 0:
                kx = x1
            ky = y0
            if sy > 0:
                ky = y1
            tx = (float(kx) - px) * ivx
            ty = (float(ky) - py) * ivy
            t_out = wp.max(wp.min(tx, ty), t_in)
            t_end = wp.min(t_out, t_exit)
            z_in = oz + t_in * dz
            z_end = oz + t_end * dz
            if wp.min(z_in, z_end) <= hv:
                if level == 0:
                    # Hit in this cell: a wall (or the origin's column) at t_in, else the column top.
                    if z_in <= hv:
                        result = t_in
                    else:
                        result = wp.clamp((hv - oz) / dz, t_in, t_end)
                    break
                # Descend to the child node holding the ray at t_in: the ancestor of the exact
                # cell (fx, fy) when it is known, else from the position (clamped into this node:
                # the entry point lies on its boundary up to rounding).
                level = level - 1
                shift = _level_shift(level, block_log2, ratio_log2)
                gx = fx
                gy = fy
                if fine_valid == 0:
                    gx = int(wp.floor(px + t_in * dx * inv_res))
                    gy = int(wp.floor(py + t_in * dy * inv_res))
                # (>> is an arithmetic shift: floor division, also for a cell −1 off by rounding)
                cx = wp.clamp(gx >> shift, x0 >> shift, (x1 - 1) >> shift)
                cy = wp.clamp(gy >> shift, y0 >> shift, (y1 - 1) >> shift)
                continue
            if t_out >= t_exit:
                break  # left the tile or reached max_range
            t_in = t_out
            x_first = tx < ty  # tie rule of the reference: y first at equal times
            if x_first:
                cx = cx + sx
            else:
                cy = cy + sy
            if cx < 0 or (cx << shift) >= n_cols or cy < 0 or (cy << shift) >= n_rows:
                break
            if level > 0:
                fine_valid = 0
                if dz >= 0.0 and oz + t_in * dz > hmax:
                    break  # climbing above the highest column
            # Climb while the step crossed into a new parent node.
            while level < top:
                up = block_log2  # log2 of the children per side of the parent node
                if level == 1:
                    up = ratio_log2
                mask = (1 << up) - 1
                ci = cy
                sc = sy
                if x_first:
                    ci = cx
                    sc = sx
                if not ((sc > 0 and (ci & mask) == 0) or (sc < 0 and (ci & mask) == mask)):
                    break
                if level == 0:
                    fx = cx
                    fy = cy
                    fine_valid = 1  # (fx, fy) stay valid for a descent back into this cell
                cx = cx >> up
                cy = cy >> up
                shift = shift + up
                level = level + 1

    # Goal marker: set when it is entered within range and strictly before the terrain.
    centre = wp.vec3(goals[n, 0], goals[n, 1], goals[n, 2])
    ts = _sphere_entry(wp.vec3(ox, oy, oz), wp.vec3(dx, dy, dz), centre, goals[n, 3])
    hit = wp.uint8(0)
    if ts <= max_range and ts < result:
        hit = wp.uint8(1)
    ranges[n, p] = result
    goal_hit[n, p] = hit
    if iterations.shape[0] > 0:  # optional instrumentation (bench): loop iterations per ray
        iterations[n, p] = n_iter


# ------------------------------------------------------------------------------------------------
# Host wrapper
# ------------------------------------------------------------------------------------------------
_NO_COUNTS: dict[str, wp.array] = {}


def _no_counts(device: Any) -> wp.array:
    """An empty (0, 0) int32 array per device: 'no iteration counts wanted' (no allocation per call)."""
    key = str(device)
    if key not in _NO_COUNTS:
        _NO_COUNTS[key] = wp.empty((0, 0), dtype=wp.int32, device=device)
    return _NO_COUNTS[key]


def _contiguous(x: Any) -> Any:
    return x.contiguous() if is_torch(x) else np.ascontiguousarray(x)


def raycast(
    accel: dict[str, Any],
    resolution: float,
    tile: Any,
    origins: Any,
    rotations: Any,
    directions: Any,
    goals: Any,
    max_range: float,
    out: tuple[Any, Any] | None = None,
    *,
    iterations: wp.array | None = None,
) -> tuple[Any, Any]:
    """Ranges to S and goal bits for every (environment, ray) pair, in one launch (§7).

    Arguments are assumed valid (``leap.api.Backend.raycast`` checks them).

    Args:
        accel: Output of :func:`build_accel` for the scene's heights.
        resolution: Cell size r [m].
        tile: Tile index of each environment, shape (N,), int32/int64.
        origins: Ray origins [m], shape (N, 3), float32.
        rotations: Camera-to-world rotations, shape (N, 3, 3), float32.
        directions: Unit camera-frame ray directions, shape (P, 3), float32.
        goals: Goal sphere centre xyz and radius [m], shape (N, 4), float32.
        max_range: Range clip [m].
        out: Optional ``(ranges (N, P) float32, goal_hit (N, P) bool)`` to write into.
        iterations: Optional Warp array (N, P) int32 on the same device that receives the number
            of walk iterations of every ray (a measurement aid for the benchmarks).

    Returns:
        ``(ranges, goal_hit)``: ranges [m], shape (N, P), float32 (+inf no hit, 0 origin in S);
        goal_hit, shape (N, P), bool. Same array kind and device as ``origins``.
    """
    device = rt.device_of(origins)
    n, p = int(origins.shape[0]), int(directions.shape[0])
    if out is None:
        ranges = rt.empty_like_kind(origins, (n, p), np.float32)
        goal_hit = rt.empty_like_kind(origins, (n, p), np.bool_)
    else:
        ranges, goal_hit = out
    if n == 0 or p == 0:
        return ranges, goal_hit
    if is_torch(tile):
        import torch

        tile32 = tile.to(dtype=torch.int32)  # a no-op for int32 tiles; stays on the device
    else:
        tile32 = np.asarray(tile, np.int32)
    h_wp, coarse, coarse2 = accel["heights"], accel["coarse"], accel["coarse2"]
    n_rows, n_cols = h_wp.shape[1], h_wp.shape[2]
    # Each iteration steps one node along x or y at some level, or descends one level; a node is
    # entered at most once per level, and each entry costs at most one descent.
    max_iter = (
        2 * (n_rows + n_cols + coarse.shape[1] + coarse.shape[2] + coarse2.shape[1] + coarse2.shape[2]) + 16
    )
    with rt.stream_scope(origins):
        rt.launch(
            _raycast_kernel,
            (n, p),
            [
                h_wp,
                coarse,
                coarse2,
                accel["tile_max"],
                int(accel["block"]).bit_length() - 1,
                int(accel["ratio"]).bit_length() - 1,  # log2 B, log2 R
                float(1.0 / resolution),
                max_iter,
                rt.wrap(_contiguous(tile32), wp.int32, device),
                rt.wrap(_contiguous(origins), wp.float32, device),
                rt.wrap(_contiguous(rotations), wp.float32, device),
                rt.wrap(_contiguous(directions), wp.float32, device),
                rt.wrap(_contiguous(goals), wp.float32, device),
                float(max_range),
                rt.wrap(ranges, wp.float32, device),
                rt.wrap(goal_hit, wp.uint8, device),
                _no_counts(device) if iterations is None else iterations,
            ],
            device,
        )
    return ranges, goal_hit
