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
scene on the scene's device:

* ``coarse`` — max of each B × B block of cells, shape (T, ceil(H/B), ceil(W/B));
* ``coarse2`` — max of each R × R group of blocks, shape (T, ceil(H/(B·R)), ceil(W/(B·R)));
* ``tile_max`` — the maximum of each tile, shape (T,);
* ``levels`` — what the walk reads: one flat float32 array holding, per tile, the cells, then
  ``coarse``, then ``coarse2``, each row-major (a copy: 1.07 × the heights' memory at B = R = 4).

The walk is one loop over a three-level state (group, block or cell), which keeps divergence
low on a GPU. At a node of level ≥ 1 it tests the ray's segment through the node: z is linear,
so if z > the node's max at both ends no cell inside can be hit and the node is skipped with
one step; otherwise it descends one level at the ray's position. After each step it climbs back
while the step crossed into a new parent node. A ray that climbs (d_z ≥ 0) above ``tile_max``
stops at once (the sky half of a level camera costs one iteration). B and R are powers of two,
so node indices move between levels by shifts and masks (no integer division in the loop).
B = R = 4 was chosen by measuring the walk's iterations per ray on camera rays over a 640 × 400
tile (``docs/backend-warp.md``); every choice returns bit-identical output.

**Stages.** The kernel calls one ``wp.func`` per stage (inlined by the compiler: the same code
as one body): :func:`_world_direction`, :func:`_step_sign`, :func:`_tile_entry` (the clip to the
tile), :func:`_sphere_entry` (the goal), :func:`_below_tile_top`, :func:`_walk` (the loop, which
calls :func:`_start_node`, :func:`_cell_surface_hit`, :func:`_descend`, :func:`_next_node`,
:func:`_climb` and :func:`_enter_level`), then the write-out. Warp passes scalars by value, so
each stage returns the state it changes.

**Instruction economy** (the kernel is bound by integer/logic issue on a GPU, not by memory).
A node is held by its two *exit lines* (kx, ky) [cells] — the grid lines the ray leaves it through
— their exact float copies, and its int32 index into ``levels``; every other per-level value
(node side, row width, step increments, the parent's edge mask) lives in registers recomputed only
when the level changes. The common iteration — a step to the next node of the same level — is
one load, the two crossing times, the segment test, and a few adds and selects: no per-level
branch, no index recomputation, no int/float conversion. Whether a step enters a new parent is
one mask test of the crossed line (line & (parent side − 1) ≠ 0: same parent). Loads bypass
Warp's array indexing (negative-index wrap and 64-bit stride products) through a one-line native
function. The module is compiled without FMA contraction (``fuse_fp: False``), so CUDA computes
exactly the float32 operations the CPU device computes: the same bits on both devices, and the
crossing time of a tile edge equals ``t_exit`` exactly, which keeps the walk inside the tile
without a bounds check.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import warp as wp

from leap._arrays import is_torch
from leap.backends.warp import runtime as rt

# Forward kernels only: no adjoints are generated or compiled (halves compile time and code size).
wp.set_module_options({"enable_backward": False, "fuse_fp": False})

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


@wp.kernel
def _pack_kernel(
    level: wp.array3d(dtype=wp.float32), offset: int, tile_len: int, levels: wp.array(dtype=wp.float32)
):
    """levels[t·tile_len + offset + y·w + x] = level[t, y, x]: one level, row-major, into each tile's block."""
    t, y, x = wp.tid()
    levels[t * tile_len + offset + y * level.shape[2] + x] = level[t, y, x]


def build_accel(heights: Any, *, block: int = COARSE_BLOCK, ratio: int = GROUP_RATIO) -> dict[str, Any]:
    """Acceleration maps of every tile, built on the heights' device (§7, conservative).

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32 (NumPy array or torch tensor),
            T, H, W ≥ 1.
        block: Block side B [cells], a power of two (1 disables all skipping: every cell is walked).
        ratio: Blocks per group side R, a power of two (1 disables the group level).

    Returns:
        ``{"heights": wp.array (T, H, W) view of heights, "levels": wp.array (T·L,),
        "coarse": wp.array (T, Hb, Wb), "coarse2": wp.array (T, Hg, Wg), "tile_max": wp.array (T,),
        "block": B, "ratio": R}`` with Hb = ceil(H/B), Wb = ceil(W/B), Hg = ceil(Hb/R),
        Wg = ceil(Wb/R) (max over the group's blocks); ``levels`` holds per tile t, from t·L on,
        the heights, coarse and coarse2 row-major, L = H·W + Hb·Wb + Hg·Wg float32 entries.

    Raises:
        ValueError: block or ratio not a power of two ≥ 1, T·L ≥ 2^31 (the walk's int32 index), or
            max(H, W) + B·R > 2^24 (grid lines as exact float32 integers).
    """
    block, ratio = int(block), int(ratio)
    if block < 1 or ratio < 1 or block & (block - 1) or ratio & (ratio - 1):
        raise ValueError(
            f"block and ratio must be powers of two ≥ 1 (the walk shifts by their log2), "
            f"got block={block}, ratio={ratio}"
        )
    t, h, w = (int(s) for s in heights.shape)
    hb, wb = -(-h // block), -(-w // block)
    hg, wg = -(-hb // ratio), -(-wb // ratio)
    tile_len = h * w + hb * wb + hg * wg
    if t * tile_len >= 2**31:
        raise ValueError(
            f"heights of shape {(t, h, w)} need T·L = {t * tile_len} entries in `levels`, which the "
            f"walk indexes with int32: at most 2^31 − 1 (use fewer tiles per scene)"
        )
    if max(h, w) + block * ratio > 2**24:
        raise ValueError(
            f"heights of shape {(t, h, w)}: H and W + B·R must be ≤ 2^24 cells (the walk keeps grid "
            f"lines as exact float32 integers)"
        )
    device = rt.device_of(heights)
    if is_torch(heights):
        heights = heights.contiguous()
    else:
        heights = np.ascontiguousarray(heights)
    with rt.stream_scope(heights):
        h_wp = rt.wrap(heights, wp.float32, device)
        coarse = wp.empty((t, hb, wb), dtype=wp.float32, device=device)
        coarse2 = wp.empty((t, hg, wg), dtype=wp.float32, device=device)
        tile_max = wp.empty((t,), dtype=wp.float32, device=device)
        rt.launch(_coarse_max_kernel, (t, hb, wb), [h_wp, block, coarse], device)
        rt.launch(_coarse_max_kernel, (t, hg, wg), [coarse, ratio, coarse2], device)
        rt.launch(_tile_max_kernel, t, [coarse2, tile_max], device)
        levels = wp.empty(t * tile_len, dtype=wp.float32, device=device)
        for level, offset in ((h_wp, 0), (coarse, h * w), (coarse2, h * w + hb * wb)):
            rt.launch(_pack_kernel, level.shape, [level, offset, tile_len, levels], device)
    # h_wp views `heights` without a copy (and keeps a reference to it): changing the scene's heights
    # in place afterwards would leave the maps stale — build a new scene instead.
    return {
        "heights": h_wp,
        "levels": levels,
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


@wp.func_native("return levels.data[i];")
def _load(levels: wp.array(dtype=wp.float32), i: int) -> float:
    """levels[i] without Warp's negative-index wrap and 64-bit stride products (i is in range)."""
    ...


@wp.struct
class _Grid:
    """The layout of the walk's levels in ``levels`` (uniform over a launch)."""

    n_rows: int
    """H [cells]."""
    n_cols: int
    """W [cells]; also the row width of level 0."""
    top: int
    """The coarsest level: 0 (B = 1), 1 (R = 1) or 2."""
    shift1: int
    """log2 of the side [cells] of a level-1 node (log2 B)."""
    shift2: int
    """log2 of the side [cells] of a level-2 node (log2 B·R)."""
    width1: int
    """Row width [nodes] of level 1 (ceil(W/B))."""
    width2: int
    """Row width [nodes] of level 2 (ceil(W/(B·R)))."""
    offset1: int
    """Start of level 1 in a tile's block of ``levels`` (level 0 starts at 0)."""
    offset2: int
    """Start of level 2 in a tile's block of ``levels``."""
    tile_len: int
    """Entries of one tile's block of ``levels``."""
    pmask0: int
    """side − 1 [cells] of a level-1 node (B − 1), −1 when level 1 is absent: a grid line k is an
    edge of the level-1 nodes iff k & pmask0 == 0 (−1 matches k = 0 only, a line the walk never
    crosses: leaving the tile ends it first)."""
    pmask1: int
    """The same for level 2 (B·R − 1, or −1)."""


@wp.func
def _shift_of(grid: _Grid, level: int) -> int:
    """log2 of the side [cells] of a node of ``level``."""
    return wp.where(level == 0, 0, wp.where(level == 1, grid.shift1, grid.shift2))


@wp.func
def _enter_level(
    grid: _Grid, level: int, kx: int, ky: int, hx: int, hy: int, sx: int, sy: int, tile_off: int
):
    """The walk's registers derived from (level, kx, ky), recomputed only when the level changes.

    Returns:
        (shift, idx, pmask, dkx, dky, didx_y, fkx, fky, fdkx, fdky): node side 2^shift [cells]; the
        node's index in ``levels``; the parent level's pmask (−1 at the top); the steps of kx, ky
        [cells] and of idx along y; float copies of kx, ky, dkx, dky (exact: integers < 2^24).
    """
    is0 = level == 0
    is1 = level == 1
    shift = wp.where(is0, 0, wp.where(is1, grid.shift1, grid.shift2))
    width = wp.where(is0, grid.n_cols, wp.where(is1, grid.width1, grid.width2))
    offset = wp.where(is0, 0, wp.where(is1, grid.offset1, grid.offset2))
    pmask = wp.where(is0, grid.pmask0, wp.where(is1, grid.pmask1, -1))
    idx = tile_off + offset + ((ky >> shift) - hy) * width + (kx >> shift) - hx
    dkx = sx * (1 << shift)
    dky = sy * (1 << shift)
    return shift, idx, pmask, dkx, dky, sy * width, float(kx), float(ky), float(dkx), float(dky)


@wp.func
def _world_direction(
    # In:
    rotations: wp.array3d(dtype=wp.float32),
    directions: wp.array2d(dtype=wp.float32),
    n: int,
    p: int,
):
    """d = R · d_cam: camera direction p in the world frame of environment n, as (dx, dy, dz)."""
    dc = wp.vec3(directions[p, 0], directions[p, 1], directions[p, 2])
    dx = rotations[n, 0, 0] * dc[0] + rotations[n, 0, 1] * dc[1] + rotations[n, 0, 2] * dc[2]
    dy = rotations[n, 1, 0] * dc[0] + rotations[n, 1, 1] * dc[1] + rotations[n, 1, 2] * dc[2]
    dz = rotations[n, 2, 0] * dc[0] + rotations[n, 2, 1] * dc[1] + rotations[n, 2, 2] * dc[2]
    return dx, dy, dz


@wp.func
def _step_sign(iv: float):
    """(s, h) of an axis with crossing-time step ``iv``: s = ±1 the step sign, h = 1 if s > 0
    else 0 (a node's exit line along the axis is its low line + h·side)."""
    s = 1
    h = 1
    if iv < 0.0:
        s = -1
        h = 0
    return s, h


@wp.func
def _tile_entry(
    # In:
    px: float,
    py: float,
    ivx: float,
    ivy: float,
    n_cols: int,
    n_rows: int,
    max_range: float,
):
    """(t_enter, t_exit): the ray clipped to the tile rectangle [0, W] × [0, H] (cells) and to
    [0, max_range]; empty when t_enter > t_exit."""
    tx0 = (0.0 - px) * ivx
    tx1 = (float(n_cols) - px) * ivx
    ty0 = (0.0 - py) * ivy
    ty1 = (float(n_rows) - py) * ivy
    t_enter = wp.max(0.0, wp.max(wp.min(tx0, tx1), wp.min(ty0, ty1)))
    t_exit = wp.min(max_range, wp.min(wp.max(tx0, tx1), wp.max(ty0, ty1)))
    return t_enter, t_exit


@wp.func
def _below_tile_top(t_enter: float, t_exit: float, oz: float, dz: float, hmax: float):
    """(live, z_stop): whether the walk runs at all (a ray climbing above the highest column
    ``hmax`` hits nothing), and the height above which a ray with d_z ≥ 0 can hit nothing further
    on (+inf for a descending ray)."""
    live = t_enter <= t_exit
    if live and dz >= 0.0 and oz + t_enter * dz > hmax:
        live = False  # climbing above the highest column: no hit
    z_stop = float(wp.inf)
    if dz >= 0.0:
        z_stop = hmax
    return live, z_stop


@wp.func
def _start_node(
    # In:
    grid: _Grid,
    px: float,
    py: float,
    dx: float,
    dy: float,
    inv_res: float,
    t_enter: float,
    hx: int,
    hy: int,
):
    """(fx, fy, level, kx, ky): the ray's cell at ``t_enter`` and the top-level node holding it,
    by its exit lines (kx, ky) [cells]."""
    fx = wp.clamp(int(wp.floor(px + t_enter * dx * inv_res)), 0, grid.n_cols - 1)
    fy = wp.clamp(int(wp.floor(py + t_enter * dy * inv_res)), 0, grid.n_rows - 1)
    level = grid.top
    shift = _shift_of(grid, level)
    kx = ((fx >> shift) + hx) << shift
    ky = ((fy >> shift) + hy) << shift
    return fx, fy, level, kx, ky


@wp.func
def _cell_surface_hit(z_in: float, z_top: float, oz: float, dz: float, t_in: float, t_end: float) -> float:
    """Range of the hit in a cell of height ``z_top`` entered at ``t_in`` (height ``z_in``): a
    wall (or the origin's column) at t_in, else the column top, within [t_in, t_end]."""
    if z_in <= z_top:
        return t_in
    return wp.clamp((z_top - oz) / dz, t_in, t_end)


@wp.func
def _descend(
    # In:
    grid: _Grid,
    level: int,
    shift: int,
    kx: int,
    ky: int,
    hx: int,
    hy: int,
    fx: int,
    fy: int,
    fine_valid: int,
    px: float,
    py: float,
    dx: float,
    dy: float,
    inv_res: float,
    t_in: float,
):
    """(level, kx, ky) of the child node holding the ray at ``t_in``: the ancestor of the exact
    cell (fx, fy) when it is known (``fine_valid``), else from the position (clamped into this
    node: the entry point lies on its boundary up to rounding)."""
    size = 1 << shift
    x0 = kx - hx * size
    y0 = ky - hy * size
    x1 = wp.min(x0 + size, grid.n_cols)
    y1 = wp.min(y0 + size, grid.n_rows)
    child = level - 1
    child_shift = _shift_of(grid, child)
    gx = fx
    gy = fy
    if fine_valid == 0:
        gx = int(wp.floor(px + t_in * dx * inv_res))
        gy = int(wp.floor(py + t_in * dy * inv_res))
    # (>> is an arithmetic shift: floor division, also for a cell −1 off by rounding)
    kx_child = (wp.clamp(gx >> child_shift, x0 >> child_shift, (x1 - 1) >> child_shift) + hx) << child_shift
    ky_child = (wp.clamp(gy >> child_shift, y0 >> child_shift, (y1 - 1) >> child_shift) + hy) << child_shift
    return child, kx_child, ky_child


@wp.func
def _next_node(
    # In:
    x_first: bool,
    kx: int,
    ky: int,
    fkx: float,
    fky: float,
    idx: int,
    dkx: int,
    dky: int,
    fdkx: float,
    fdky: float,
    sx: int,
    didx_y: int,
):
    """(kx, ky, fkx, fky, idx) of the next node of the same level along x (``x_first``) or y."""
    return (
        wp.where(x_first, kx + dkx, kx),
        wp.where(x_first, ky, ky + dky),
        wp.where(x_first, fkx + fdkx, fkx),
        wp.where(x_first, fky, fky + fdky),
        idx + wp.where(x_first, sx, didx_y),
    )


@wp.func
def _climb(
    # In:
    grid: _Grid,
    level: int,
    shift: int,
    line: int,
    x_first: bool,
    kx: int,
    ky: int,
    fx: int,
    fy: int,
    hx: int,
    hy: int,
    sx: int,
    sy: int,
):
    """(level, kx, ky, fx, fy, fine_valid) after a step across ``line``, an edge of the parent
    node (and of the grandparent when it is also a multiple of the grandparent's side): the walk
    continues in the node the step enters at that level. From level 0, (fx, fy) become the cell
    entered and stay valid for a descent back into it."""
    up = level + 1
    if level == 0 and (line & grid.pmask1) == 0:
        up = 2
    fine_valid = 0
    fx_new = fx
    fy_new = fy
    if level == 0:
        fx_new = kx - hx + wp.where(x_first, sx, 0)
        fy_new = ky - hy + wp.where(x_first, 0, sy)
        fine_valid = 1
    old_size = 1 << shift
    size = 1 << _shift_of(grid, up)
    kx_new = kx
    ky_new = ky
    if x_first:
        kx_new = line + sx * size
        ky_new = ((ky - hy * old_size) & (-size)) + hy * size
    else:
        ky_new = line + sy * size
        kx_new = ((kx - hx * old_size) & (-size)) + hx * size
    return up, kx_new, ky_new, fx_new, fy_new, fine_valid


@wp.func
def _walk(
    # In:
    levels: wp.array(dtype=wp.float32),
    grid: _Grid,
    tile_off: int,
    max_iter: int,
    px: float,
    py: float,
    oz: float,
    dx: float,
    dy: float,
    dz: float,
    inv_res: float,
    ivx: float,
    ivy: float,
    sx: int,
    sy: int,
    hx: int,
    hy: int,
    t_enter: float,
    t_exit: float,
    z_stop: float,
):
    """(range, iterations): the first hit of the ray on S over [t_enter, t_exit] (+inf for none).

    One loop over a three-level state (0 = cells, 1 = blocks of B cells, 2 = groups of R blocks).
    The node is held by its exit lines (kx, ky) [cells], the grid lines through which the ray
    leaves it along x and y (for a partial node at the far tile edge: beyond the edge, crossed no
    earlier than the edge, i.e. at t ≥ t_exit), and by its index ``idx`` in ``levels``; the rest
    of the state is derived from them by :func:`_enter_level`.
    """
    result = float(wp.inf)
    n_iter = int(0)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
    t_in = t_enter
    fx, fy, level, kx, ky = _start_node(grid, px, py, dx, dy, inv_res, t_enter, hx, hy)
    # (fx, fy) hold the ray's cell at t_in while fine_valid is 1.
    fine_valid = int(1)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
    shift, idx, pmask, dkx, dky, didx_y, fkx, fky, fdkx, fdky = _enter_level(
        grid, level, kx, ky, hx, hy, sx, sy, tile_off
    )
    z_in = oz + t_in * dz
    while n_iter < max_iter:
        n_iter += 1
        hv = _load(levels, idx)  # the node's max height [m]
        tx = (fkx - px) * ivx
        ty = (fky - py) * ivy
        # The step's axis (the reference's tie rule: y first at equal times) and the exit line
        # it crosses, both here, so that the compiler keeps them rather than recomputing tx, ty.
        x_first = tx < ty
        line = wp.where(x_first, kx, ky)
        t_out = wp.max(wp.min(tx, ty), t_in)
        t_end = wp.min(t_out, t_exit)
        z_end = oz + t_end * dz
        if wp.min(z_in, z_end) <= hv:
            if level == 0:
                result = _cell_surface_hit(z_in, hv, oz, dz, t_in, t_end)
                break
            level, kx, ky = _descend(
                grid, level, shift, kx, ky, hx, hy, fx, fy, fine_valid, px, py, dx, dy, inv_res, t_in
            )
            shift, idx, pmask, dkx, dky, didx_y, fkx, fky, fdkx, fdky = _enter_level(
                grid, level, kx, ky, hx, hy, sx, sy, tile_off
            )
            continue
        if t_out >= t_exit or z_end > z_stop:
            break  # left the tile or reached max_range, or climbing above the highest column
        t_in = t_out
        z_in = z_end
        # Step across `line`. It is never a tile edge (line 0, W or H), so every load stays
        # inside the tile: an edge line k is crossed at (k − p)·(1/d), the very float32
        # expression that gave t_exit (exactly: the module is compiled without FMA
        # contraction), or later for a partial node's line beyond the edge, so t_out ≥ t_exit
        # and the walk stopped above.
        if (line & pmask) != 0:
            # The common case: the next node of the same level (same parent). (fine_valid
            # matters at a descent only, and every way from here back to a descent passes a
            # climb, which sets it.)
            kx, ky, fkx, fky, idx = _next_node(
                x_first, kx, ky, fkx, fky, idx, dkx, dky, fdkx, fdky, sx, didx_y
            )
            fine_valid = 0
            continue
        level, kx, ky, fx, fy, fine_valid = _climb(
            grid, level, shift, line, x_first, kx, ky, fx, fy, hx, hy, sx, sy
        )
        shift, idx, pmask, dkx, dky, didx_y, fkx, fky, fdkx, fdky = _enter_level(
            grid, level, kx, ky, hx, hy, sx, sy, tile_off
        )
    return result, n_iter


@wp.kernel
def _raycast_kernel(
    # Scene:
    levels: wp.array(dtype=wp.float32),
    tile_max: wp.array(dtype=wp.float32),
    grid: _Grid,
    inv_res: float,
    max_iter: int,
    # In:
    tile: wp.array(dtype=wp.int32),
    origins: wp.array2d(dtype=wp.float32),
    rotations: wp.array3d(dtype=wp.float32),
    directions: wp.array2d(dtype=wp.float32),
    goals: wp.array2d(dtype=wp.float32),
    max_range: float,
    # Out:
    ranges: wp.array2d(dtype=wp.float32),
    goal_hit: wp.array2d(dtype=wp.uint8),
    iterations: wp.array2d(dtype=wp.int32),
):
    n, p = wp.tid()
    ti = tile[n]
    dx, dy, dz = _world_direction(rotations, directions, n, p)
    ox = origins[n, 0]
    oy = origins[n, 1]
    oz = origins[n, 2]
    # Cell units relative to the tile corner: grid line k is at px = k.
    px = ox * inv_res
    py = oy * inv_res
    ivx = _inv(dx * inv_res)  # dt per cell along x [m/cell], signed
    ivy = _inv(dy * inv_res)
    sx, hx = _step_sign(ivx)
    sy, hy = _step_sign(ivy)
    t_enter, t_exit = _tile_entry(px, py, ivx, ivy, grid.n_cols, grid.n_rows, max_range)
    # The goal sphere's entry parameter, computed before the walk (fewer values live across it).
    centre = wp.vec3(goals[n, 0], goals[n, 1], goals[n, 2])
    ts = _sphere_entry(wp.vec3(ox, oy, oz), wp.vec3(dx, dy, dz), centre, goals[n, 3])
    live, z_stop = _below_tile_top(t_enter, t_exit, oz, dz, tile_max[ti])
    result = float(wp.inf)
    n_iter = int(0)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
    if live:
        result, n_iter = _walk(
            levels, grid, ti * grid.tile_len, max_iter, px, py, oz, dx, dy, dz, inv_res, ivx, ivy,
            sx, sy, hx, hy, t_enter, t_exit, z_stop,
        )  # fmt: skip
    # Goal marker: set when it is entered within range and strictly before the terrain.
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
    (hb, wb), (hg, wg) = coarse.shape[1:], coarse2.shape[1:]
    block, ratio = int(accel["block"]), int(accel["ratio"])
    grid = _Grid()
    grid.n_rows, grid.n_cols = n_rows, n_cols
    grid.top = 0 if block == 1 else (1 if ratio == 1 else 2)
    grid.shift1 = block.bit_length() - 1
    grid.shift2 = (block * ratio).bit_length() - 1
    grid.width1, grid.width2 = wb, wg
    grid.offset1, grid.offset2 = n_rows * n_cols, n_rows * n_cols + hb * wb
    grid.tile_len = n_rows * n_cols + hb * wb + hg * wg
    grid.pmask0 = block - 1 if grid.top >= 1 else -1
    grid.pmask1 = block * ratio - 1 if grid.top >= 2 else -1
    # Each iteration steps one node along x or y at some level, or descends one level; a node is
    # entered at most once per level, and each entry costs at most one descent.
    max_iter = 2 * (n_rows + n_cols + hb + wb + hg + wg) + 16
    with rt.stream_scope(origins):
        rt.launch(
            _raycast_kernel,
            (n, p),
            [
                accel["levels"],
                accel["tile_max"],
                grid,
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
