"""Exact column-model raycasting in Taichi (§1, §7), batched over (environment, ray).

One kernel launch covers all N × P rays. Each ray is clipped to the tile's xy rectangle, to
``max_range`` and to the tile's highest column, then walks the cells it crosses (a 2D DDA in
*cell units relative to the tile*, z kept in metres). In each cell [t_in, t_out] the first point
of S is the entry point (a wall, or the origin inside S) if z(t_in) ≤ h, else the top hit
t = (h − z0)/dz if the ray sinks to h before t_out. Cell boundaries are recomputed from the
integer cell index each step (t = (ix + 1 − u0)/du), never accumulated, so float32 stepping
does not drift; t only grows (t ← max(t, t_boundary)).

Conservative leaps (all optional, built once per scene by :func:`build_accel`):

* **max-mipmap** — max-pooled height grids at block sizes ``mip_blocks`` (coarsest first). If
  the ray stays above a block's maximum over its whole segment in the block it jumps to the
  block's exit face (a single block size is the plain coarse broad-phase grid).
* **occupancy distance transform** — for K height levels z_k per tile, the Chebyshev distance
  D_k to the nearest column higher than z_k. A ray above z_k at cell c leaps to where it leaves
  the square of cells within D_k − 1 of c, or sinks to z_k, whichever is first.

Both only skip cells whose columns lie entirely below the ray, so the output equals the plain
DDA's; the measured speed of each variant is in ``docs/backend-taichi.md``.

The kernel is a short loop over (environment, ray) calling one ``ti.func`` per stage (inlined, so
the compiled code is the one of a single body): :func:`_ray_setup` (origin and world direction),
:func:`_tile_entry` (the segment inside the tile, :func:`_axis_entry` per axis), per walk
iteration :func:`_mip_leap` per level and :func:`_dt_leap` (the leaps), :func:`_cell_step` (the
exact cell test and DDA step), then :func:`_goal_sphere_hit`. The walk's functions take the
clipped ray as one :class:`_Ray` and the walk's state (cell, t, leap flags) as one
:class:`_Walk`, a ``ti.template()`` argument, which a ``ti.func`` updates in place.

The goal sphere is intersected analytically with the stable perpendicular-distance form of the
discriminant (ρ² − |oc − (oc·d)d|²), and its bit is set when its entry range is ≤ ``max_range``
and strictly below the terrain range (an origin inside the sphere enters it at t = 0).
"""

# No `from __future__ import annotations` here: Taichi reads kernel annotations as objects.
from dataclasses import dataclass
from typing import Any

import numpy as np

from leap.backends import accel as host_accel
from leap.backends.taichi import runtime as rt
from leap.backends.taichi.runtime import ti

__all__ = ["DEFAULT_ACCEL", "RaycastAccel", "build_accel", "raycast"]


@dataclass(frozen=True, kw_only=True)
class RaycastAccel:
    """Which conservative acceleration maps the Taichi raycaster builds and uses (§7)."""

    mip_blocks: tuple[int, ...] = (8, 32)
    """Block sides [cells] of the max-pooled grids, powers of two ≥ 2, any order (used coarsest
    first); () = none."""
    dt_levels: int = 0
    """Height levels K of the occupancy distance transform; 0 = not used."""

    def __post_init__(self) -> None:
        if any(int(b) < 2 or int(b) & (int(b) - 1) for b in self.mip_blocks):
            raise ValueError(f"mip_blocks must all be powers of two ≥ 2 cells, got {self.mip_blocks}")
        if int(self.dt_levels) < 0:
            raise ValueError(f"dt_levels must be ≥ 0, got {self.dt_levels}")


DEFAULT_ACCEL = RaycastAccel()
"""The configuration chosen by the CPU measurement in ``docs/backend-taichi.md``."""


def build_accel(heights: Any, config: RaycastAccel = DEFAULT_ACCEL) -> dict[str, Any]:
    """Acceleration maps for a scene, as arrays of the same kind/device as ``heights``.

    Args:
        heights: Terrain heights [m], shape (T, H, W), float32 (NumPy or torch).
        config: Which maps to build.

    Returns:
        Dict with ``hmax`` (T,) float32 tile maxima [m]; ``mip`` (T, Lv, Hc, Wc) float32 and
        ``block_shift`` (Lv,) int32 (block side = 2^shift), coarsest first; ``dt`` (T, K, H, W) int16 and ``levels`` (T, K)
        float32 (dummy size-1 arrays when unused); and ``config``.
    """
    h = rt.to_host(heights)
    t = h.shape[0]
    blocks = sorted({int(b) for b in config.mip_blocks}, reverse=True)
    if blocks:
        mip = host_accel.max_mipmap(h, blocks)
    else:
        mip = np.full((t, 1, 1, 1), np.inf, np.float32)
    if config.dt_levels:
        levels = host_accel.occupancy_levels(h, config.dt_levels)
        dist = host_accel.occupancy_distance(h, levels)
    else:
        levels = np.full((t, 1), np.inf, np.float32)
        dist = np.zeros((t, 1, 1, 1), np.int16)
    maps = {
        "hmax": h.reshape(t, -1).max(axis=1).astype(np.float32),
        "mip": mip,
        "block_shift": np.asarray([b.bit_length() - 1 for b in blocks] or [0], np.int32),
        "levels": levels,
        "dt": dist,
    }
    out: dict[str, Any] = {k: rt.from_numpy(heights, v) for k, v in maps.items()}
    out["config"] = config
    out["num_mip"] = len(blocks)
    out["use_dt"] = bool(config.dt_levels)
    return out


@ti.func
def _exit_t(lo: ti.i32, hi: ti.i32, s: ti.i32, p0: ti.f32, inv: ti.f32) -> ti.f32:
    """Ray parameter where the coordinate p0 + t/inv leaves [lo, hi] moving with sign s."""
    te = ti.math.inf
    if s > 0:
        te = (ti.cast(hi, ti.f32) - p0) * inv
    elif s < 0:
        te = (ti.cast(lo, ti.f32) - p0) * inv
    return te


@ti.func
def _floor_clamped(p: ti.f32, lo: ti.i32, hi: ti.i32) -> ti.i32:
    """floor(p) clamped to [lo, hi]."""
    return ti.max(lo, ti.min(hi, ti.cast(ti.floor(p), ti.i32)))


@ti.func
def _ray_setup(
    # In:
    origins: ti.template(),
    rotations: ti.template(),
    directions: ti.template(),
    n: ti.i32,
    p: ti.i32,
):
    """The origin o [m] of environment n and the world direction d = R_n · d_cam,p of its ray p.

    Returns:
        (ox, oy, oz, dx, dy, dz).
    """
    ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
    cx, cy, cz = directions[p, 0], directions[p, 1], directions[p, 2]
    dx = rotations[n, 0, 0] * cx + rotations[n, 0, 1] * cy + rotations[n, 0, 2] * cz
    dy = rotations[n, 1, 0] * cx + rotations[n, 1, 1] * cy + rotations[n, 1, 2] * cz
    dz = rotations[n, 2, 0] * cx + rotations[n, 2, 1] * cy + rotations[n, 2, 2] * cz
    return ox, oy, oz, dx, dy, dz


@ti.func
def _axis_entry(
    # In:
    p0: ti.f32,
    dp: ti.f32,
    size: ti.i32,
    # In/out:
    t0: ti.template(),
    t1: ti.template(),
):
    """Clip [t0, t1] to where the coordinate p0 + t·dp [cells] lies in the closed [0, size].

    Components below 1e-30 cells/m count as 0 (their reciprocal would overflow to inf·0 = NaN):
    such a ray keeps [t0, t1] if p0 is inside, else gets the empty t1 = −1.

    Returns:
        (s, inv): the step sign (−1, 0 or 1) and 1/dp (0 for a zero component).
    """
    s = 0
    inv = 0.0
    if ti.abs(dp) > 1e-30:
        s = 1 if dp > 0.0 else -1
        inv = 1.0 / dp
        ta = -p0 * inv
        tb = (ti.cast(size, ti.f32) - p0) * inv
        t0 = ti.max(t0, ti.min(ta, tb))
        t1 = ti.min(t1, ti.max(ta, tb))
    elif p0 < 0.0 or p0 > ti.cast(size, ti.f32):  # the closed tile rectangle, as the reference
        t1 = -1.0
    return s, inv


@ti.func
def _tile_entry(
    # In:
    u0: ti.f32,
    v0: ti.f32,
    du: ti.f32,
    dv: ti.f32,
    oz: ti.f32,
    dz: ti.f32,
    hm: ti.f32,
    W: ti.i32,
    H: ti.i32,
    max_range: ti.f32,
):
    """The ray's segment [t0, t1] inside the tile rectangle, within ``max_range`` and below the
    tile's highest column ``hm`` (above it there is nothing to hit); empty when t0 > t1.

    Returns:
        (sx, sy, inv_du, inv_dv, t0, t1).
    """
    t0 = 0.0
    t1 = max_range
    sx, inv_du = _axis_entry(u0, du, W, t0, t1)
    sy, inv_dv = _axis_entry(v0, dv, H, t0, t1)
    if dz > 0.0:
        t1 = ti.min(t1, (hm - oz) / dz)
    elif dz < 0.0:
        t0 = ti.max(t0, (hm - oz) / dz)
    elif oz > hm:
        t1 = -1.0
    return sx, sy, inv_du, inv_dv, t0, t1


@ti.dataclass
class _Ray:
    """A clipped ray in cell units of its W × H tile: (u, v)(t) = (u0 + du·t, v0 + dv·t) [cells],
    z(t) = oz + dz·t [m], for t ≤ t1; sx, sy the step signs and inv_du, inv_dv = 1/du, 1/dv
    (0 for a zero component)."""

    u0: ti.f32
    v0: ti.f32
    du: ti.f32
    dv: ti.f32
    oz: ti.f32
    dz: ti.f32
    inv_du: ti.f32
    inv_dv: ti.f32
    t1: ti.f32
    sx: ti.i32
    sy: ti.i32
    W: ti.i32
    H: ti.i32


@ti.dataclass
class _Walk:
    """Where the walk is — ray parameter t [m] and the cell (ix, iy) holding the ray at t — and
    what the leaps of this iteration did: ``leapt`` (moved on), ``done`` (the ray ends)."""

    ix: ti.i32
    iy: ti.i32
    t: ti.f32
    leapt: ti.i32
    done: ti.i32


@ti.func
def _mip_leap(
    # In:
    mip: ti.template(),
    block_shift: ti.template(),
    tl: ti.i32,
    lvl: ti.template(),
    ray: ti.template(),
    # In/out:
    walk: ti.template(),
    failed_bx: ti.template(),
    failed_by: ti.template(),
):
    """Broad phase at max-mipmap level ``lvl``: if the ray stays above the maximum of the block
    holding the walk's cell over its segment in the block, leap to the block's exit face (``walk.leapt``),
    or end the ray when it ends inside the block (``walk.done``).

    The block whose test last failed is kept per level (``failed_bx``, ``failed_by``): for a ray
    that does not climb, the test's minimum z (at the block exit) stays the same inside the block,
    so it is not repeated there.
    """
    shift = block_shift[lvl]  # block side b = 2^shift (a shift, not a division)
    b = 1 << shift
    bx = walk.ix >> shift
    by = walk.iy >> shift
    known_fail = ray.dz <= 0.0 and bx == failed_bx[lvl] and by == failed_by[lvl]
    if not walk.leapt and not walk.done and not known_fail:
        x_lo = bx * b
        y_lo = by * b
        tex = _exit_t(x_lo, x_lo + b, ray.sx, ray.u0, ray.inv_du)
        tey = _exit_t(y_lo, y_lo + b, ray.sy, ray.v0, ray.inv_dv)
        te = ti.min(tex, tey, ray.t1)
        if ti.min(ray.oz + ray.dz * walk.t, ray.oz + ray.dz * te) > mip[tl, lvl, by, bx]:
            if te < ti.min(tex, tey):  # the ray ends inside the block
                walk.done = 1
            else:
                walk.leapt = 1
                if tex < tey:  # ties step y first, as the reference walk
                    walk.ix = x_lo + b if ray.sx > 0 else x_lo - 1
                    walk.iy = _floor_clamped(ray.v0 + ray.dv * te, y_lo, ti.min(y_lo + b, ray.H) - 1)
                else:
                    walk.iy = y_lo + b if ray.sy > 0 else y_lo - 1
                    walk.ix = _floor_clamped(ray.u0 + ray.du * te, x_lo, ti.min(x_lo + b, ray.W) - 1)
                walk.t = ti.max(walk.t, te)
        else:
            failed_bx[lvl] = bx
            failed_by[lvl] = by


@ti.func
def _dt_leap(
    # In:
    levels: ti.template(),
    dist: ti.template(),
    tl: ti.i32,
    ray: ti.template(),
    # In/out:
    walk: ti.template(),
):
    """Occupancy-distance leap at the highest level z_k below the ray: with D_k ≥ 2 at the
    walk's cell, leap to where the ray leaves the free square of cells within D_k − 1
    (``walk.leapt``), end it when it ends inside (``walk.done``), or resume the cell walk where it sinks
    to z_k."""
    ix, iy = walk.ix, walk.iy
    z = ray.oz + ray.dz * walk.t
    k = -1
    for kk in range(levels.shape[1]):
        if levels[tl, kk] < z:
            k = kk
    if k >= 0:
        d = ti.cast(dist[tl, k, iy, ix], ti.i32)
        if d >= 2:
            x_lo = ix - d + 1
            y_lo = iy - d + 1
            tex = _exit_t(x_lo, ix + d, ray.sx, ray.u0, ray.inv_du)
            tey = _exit_t(y_lo, iy + d, ray.sy, ray.v0, ray.inv_dv)
            te = ti.min(tex, tey, ray.t1)
            tz = ti.math.inf
            if ray.dz < 0.0:
                tz = (levels[tl, k] - ray.oz) / ray.dz
            if tz < te:
                # Sinks to z_k inside the free square: resume the DDA there.
                if tz > walk.t:
                    walk.t = tz
                    walk.ix = _floor_clamped(ray.u0 + ray.du * tz, ti.max(x_lo, 0), ti.min(ix + d, ray.W) - 1)
                    walk.iy = _floor_clamped(ray.v0 + ray.dv * tz, ti.max(y_lo, 0), ti.min(iy + d, ray.H) - 1)
            elif te < ti.min(tex, tey):
                walk.done = 1
            else:
                walk.leapt = 1
                if tex < tey:  # ties step y first, as the reference walk
                    walk.ix = ix + d if ray.sx > 0 else x_lo - 1
                    walk.iy = _floor_clamped(ray.v0 + ray.dv * te, ti.max(y_lo, 0), ti.min(iy + d, ray.H) - 1)
                else:
                    walk.iy = iy + d if ray.sy > 0 else y_lo - 1
                    walk.ix = _floor_clamped(ray.u0 + ray.du * te, ti.max(x_lo, 0), ti.min(ix + d, ray.W) - 1)
                walk.t = ti.max(walk.t, te)


@ti.func
def _cell_step(
    # In:
    heights: ti.template(),
    tl: ti.i32,
    ray: ti.template(),
    # In/out:
    walk: ti.template(),
):
    """The exact step through the walk's cell over [t, t_out]: its first point of S, else the
    step to the next cell (ties step y first, as the reference walk).

    Returns:
        (stop, hit): stop = 1 when the walk ends here — at a hit (a wall, or the origin inside S,
        at t; the column top at (h − z0)/dz), where the ray ends, or on leaving the tile; hit is
        the range of a hit, +inf otherwise.
    """
    stop = 0
    hit = ti.math.inf
    h = heights[tl, walk.iy, walk.ix]
    tnx = _exit_t(walk.ix, walk.ix + 1, ray.sx, ray.u0, ray.inv_du)
    tny = _exit_t(walk.iy, walk.iy + 1, ray.sy, ray.v0, ray.inv_dv)
    t_out = ti.min(tnx, tny, ray.t1)
    if ray.oz + ray.dz * walk.t <= h:  # wall (or the origin inside S: t = 0)
        hit = walk.t
        stop = 1
    elif ray.dz < 0.0 and ray.oz + ray.dz * t_out <= h:  # top of the column
        hit = ti.min(ti.max((h - ray.oz) / ray.dz, walk.t), t_out)
        stop = 1
    elif ti.min(tnx, tny) > ray.t1:  # the ray ends in this cell (a wall at exactly t1 still counts)
        stop = 1
    else:
        if tnx < tny:  # ties step y first, as the reference walk
            walk.ix += ray.sx
            walk.t = ti.max(walk.t, tnx)
        else:
            walk.iy += ray.sy
            walk.t = ti.max(walk.t, tny)
        if walk.ix < 0 or walk.ix >= ray.W or walk.iy < 0 or walk.iy >= ray.H:
            stop = 1
    return stop, hit


@ti.func
def _goal_sphere_hit(
    # In:
    goals: ti.template(),
    n: ti.i32,
    ox: ti.f32,
    oy: ti.f32,
    oz: ti.f32,
    dx: ti.f32,
    dy: ti.f32,
    dz: ti.f32,
    max_range: ti.f32,
    terrain_range: ti.f32,
) -> ti.u8:
    """The goal bit (§7): the ray enters environment n's goal sphere within ``max_range`` and
    strictly before the terrain (an origin inside the sphere enters it at t = 0)."""
    hit = ti.u8(0)
    radius = goals[n, 3]
    if radius > 0.0:
        ocx = ox - goals[n, 0]
        ocy = oy - goals[n, 1]
        ocz = oz - goals[n, 2]
        b_ = ocx * dx + ocy * dy + ocz * dz
        qx = ocx - b_ * dx
        qy = ocy - b_ * dy
        qz = ocz - b_ * dz
        disc = radius * radius - (qx * qx + qy * qy + qz * qz)
        if disc >= 0.0:
            sq = ti.sqrt(disc)
            if -b_ + sq >= 0.0:
                ts = ti.max(-b_ - sq, 0.0)
                if ts <= max_range and ts < terrain_range:
                    hit = ti.u8(1)
    return hit


@ti.kernel
def _raycast_kernel(
    # Scene (heights and acceleration maps):
    heights: ti.types.ndarray(dtype=ti.f32, ndim=3),
    hmax: ti.types.ndarray(dtype=ti.f32, ndim=1),
    mip: ti.types.ndarray(dtype=ti.f32, ndim=4),
    block_shift: ti.types.ndarray(dtype=ti.i32, ndim=1),
    levels: ti.types.ndarray(dtype=ti.f32, ndim=2),
    dist: ti.types.ndarray(dtype=ti.i16, ndim=4),
    # In:
    tile: ti.types.ndarray(dtype=ti.i32, ndim=1),
    origins: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rotations: ti.types.ndarray(dtype=ti.f32, ndim=3),
    directions: ti.types.ndarray(dtype=ti.f32, ndim=2),
    goals: ti.types.ndarray(dtype=ti.f32, ndim=2),
    inv_res: ti.f32,
    max_range: ti.f32,
    # Out:
    ranges: ti.types.ndarray(dtype=ti.f32, ndim=2),
    goal_hit: ti.types.ndarray(dtype=ti.u8, ndim=2),
    steps: ti.types.ndarray(dtype=ti.i32, ndim=2),
    # Compile-time switches:
    num_mip: ti.template(),
    use_dt: ti.template(),
    count_steps: ti.template(),
):
    H = heights.shape[1]
    W = heights.shape[2]
    for n, p in ti.ndrange(origins.shape[0], directions.shape[0]):
        tl = tile[n]
        ox, oy, oz, dx, dy, dz = _ray_setup(origins, rotations, directions, n, p)
        # Cell units relative to the tile corner (the world origin, §1); z stays in metres.
        u0 = ox * inv_res
        v0 = oy * inv_res
        du = dx * inv_res
        dv = dy * inv_res
        sx, sy, inv_du, inv_dv, t0, t1 = _tile_entry(u0, v0, du, dv, oz, dz, hmax[tl], W, H, max_range)

        result = ti.math.inf
        iterations = 0
        if t0 <= t1:
            ray = _Ray(
                u0=u0,
                v0=v0,
                du=du,
                dv=dv,
                oz=oz,
                dz=dz,
                inv_du=inv_du,
                inv_dv=inv_dv,
                t1=t1,
                sx=sx,
                sy=sy,
                W=W,
                H=H,
            )
            walk = _Walk(
                ix=_floor_clamped(u0 + du * t0, 0, W - 1), iy=_floor_clamped(v0 + dv * t0, 0, H - 1), t=t0
            )
            failed_bx = ti.Vector([-1] * ti.static(max(num_mip, 1)), dt=ti.i32)
            failed_by = ti.Vector([-1] * ti.static(max(num_mip, 1)), dt=ti.i32)
            while True:
                iterations += 1
                walk.leapt = 0
                walk.done = 0
                for lvl in ti.static(range(num_mip)):  # broad phase, coarsest first
                    _mip_leap(mip, block_shift, tl, lvl, ray, walk, failed_bx, failed_by)
                if ti.static(use_dt):
                    if not walk.leapt and not walk.done:
                        _dt_leap(levels, dist, tl, ray, walk)
                if walk.done:
                    break
                if walk.ix < 0 or walk.ix >= W or walk.iy < 0 or walk.iy >= H:
                    break
                stop, hit = _cell_step(heights, tl, ray, walk)
                if stop:
                    result = hit
                    break
        ranges[n, p] = result
        if ti.static(count_steps):
            steps[n, p] = iterations
        goal_hit[n, p] = _goal_sphere_hit(goals, n, ox, oy, oz, dx, dy, dz, max_range, result)


def _dummy_steps(like: Any) -> Any:
    """A 1 × 1 int32 placeholder for the unused step-count argument."""
    return rt.empty(like, (1, 1), "int32")


def raycast(
    scene: Any,
    tile: Any,
    origins: Any,
    rotations: Any,
    directions: Any,
    goals: Any,
    max_range: float,
    out: tuple[Any, Any] | None,
    *,
    steps: Any | None = None,
) -> tuple[Any, Any]:
    """Launch the raycast kernel over all (environment, ray) pairs (arguments validated by the API).

    Args:
        scene: A :class:`leap.api.Scene` built by the taichi backend.
        tile: Tile index per environment, shape (N,), int32/int64.
        origins: Ray origins [m], shape (N, 3), float32.
        rotations: Camera-to-world rotations, shape (N, 3, 3), float32.
        directions: Unit camera-frame directions, shape (P, 3), float32.
        goals: Goal sphere centre and radius [m], shape (N, 4), float32.
        max_range: Range clip [m].
        out: Optional preallocated ``(ranges, goal_hit)``.
        steps: Optional (N, P) int32 array (contiguous, same kind as the inputs) that receives the
            number of traversal iterations (leap + cell step) of each ray: the deterministic work
            measure behind the choice of acceleration (``docs/backend-taichi.md``).

    Returns:
        ``(ranges, goal_hit)``: (N, P) float32 [m] and (N, P) bool, of the inputs' kind/device.
    """
    acc = scene.accel
    rt.ensure_arch(scene.heights, origins)
    n, p = int(origins.shape[0]), int(directions.shape[0])
    if out is not None and rt.is_contiguous(out[0]) and rt.is_contiguous(out[1]):
        ranges, hit = out
    else:
        ranges, hit = rt.empty(origins, (n, p), "float32"), rt.empty(origins, (n, p), "bool")
    if n and p:
        _raycast_kernel(
            scene.heights,
            acc["hmax"],
            acc["mip"],
            acc["block_shift"],
            acc["levels"],
            acc["dt"],
            rt.as_int32(tile),
            rt.contiguous(origins),
            rt.contiguous(rotations),
            rt.contiguous(directions),
            rt.contiguous(goals),
            float(1.0 / scene.resolution),
            float(max_range),
            ranges,
            rt.as_u8(hit),
            steps if steps is not None else _dummy_steps(origins),
            acc["num_mip"],
            acc["use_dt"],
            steps is not None,
        )
    if out is not None and (ranges is not out[0]):
        rt.copy_into(out[0], ranges)
        rt.copy_into(out[1], hit)
        return out
    return ranges, hit
