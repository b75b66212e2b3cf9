"""Cost-to-go φ in Taichi (§4): Jacobi iteration of the 8-neighbour triangle update, batched.

The operator is the reference's (``leap/backends/numpy/eikonal.py``), evaluated in float32:

    φ_new(x) = min(φ(x),  min_{k, j} |p_kj|·(a(x) + (s(x)·d_kj)²) + (1 − t_j)·φ(x + e_k) + t_j·φ(x + e_{k+1}))

with p_kj = r·((1 − t_j)·e_k + t_j·e_{k+1}), d_kj = p_kj/|p_kj|, t_j = j/(K − 1) and e_k the 8
neighbour offsets in angular order (``leap.eikonal_stencil.NEIGHBOURS``). The stencil (|p|, d, t)
is computed once on the host in float64 by the shared :func:`leap.eikonal_stencil.stencil` and
passed in, so the backends cannot disagree on it. Conventions follow the reference: the sentinel
1e9 stands for +inf inside the kernel and outside the tile; infeasible cells (cost = +inf) keep
it; goal cells are pinned to 0; the default cap is ``4·(H + W)``; a sweep's residual is +inf
while a cell still leaves the sentinel.

All tiles iterate in one kernel launch per sweep over (T, H, W), ping-ponging two buffers. Each
tile stops on its own: a device-side ``active`` flag per tile is cleared by a small kernel when
its max |Δφ| (an atomic max per tile) drops below ``tol`` or it reaches the cap; a stopped tile
only copies its values through. The host reads the number of active tiles every
``CHECK_EVERY`` sweeps, so there is no per-sweep host synchronisation, yet each tile stops at
exactly the sweep where the reference's rule (max |Δφ| < tol, or the cap) holds for its
float32 iterates, and reports that sweep count and residual.

On the CPU a thread relaxes one grid row serially, and a row whose own and adjacent rows had no
change in the previous sweep is only copied (per-row flags, ping-ponged like the cell flags);
on CUDA a thread relaxes one cell.

Exact acceleration (same iterates, bit for bit, as plain Jacobi): a cell none of whose 8
neighbours changed in the previous sweep would compute φ_new = φ, since its value already is
the minimum over the same candidates; such cells are skipped. A per-cell "changed" flag is
ping-ponged with φ (initially the goal cells). Within a cell, a triangle whose two vertex values
are both ≥ the current best cannot improve it (every candidate is ≥ min of the two plus a
positive running cost) and is skipped.
"""

# No `from __future__ import annotations` here: Taichi reads kernel annotations as objects.
import warnings
from typing import Any

import numpy as np

from leap import constants as C
from leap.api import EikonalResult
from leap.backends.taichi import runtime as rt
from leap.backends.taichi.runtime import ti
from leap.eikonal_stencil import NEIGHBOURS, default_max_sweeps, stencil

__all__ = ["CHECK_EVERY", "solve"]

CHECK_EVERY = 8
"""Sweeps between host reads of the active-tile count (one device sync each)."""

_OFFSETS = tuple((int(dx), int(dy)) for dx, dy in NEIGHBOURS)


@ti.kernel
def _init(
    goal: ti.types.ndarray(dtype=ti.u8, ndim=3),
    phi: ti.types.ndarray(dtype=ti.f32, ndim=3),
    changed: ti.types.ndarray(dtype=ti.u8, ndim=3),
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    res: ti.types.ndarray(dtype=ti.f32, ndim=1),
    sweeps: ti.types.ndarray(dtype=ti.i32, ndim=1),
    row: ti.types.ndarray(dtype=ti.u8, ndim=2),
    sentinel: ti.f32,
):
    for t, iy in ti.ndrange(phi.shape[0], phi.shape[1]):
        any_goal = ti.u8(0)
        for ix in range(phi.shape[2]):
            g = goal[t, iy, ix]
            phi[t, iy, ix] = 0.0 if g != 0 else sentinel
            changed[t, iy, ix] = g
            any_goal |= g
        row[t, iy] = any_goal
    for t in range(active.shape[0]):
        active[t] = 1
        res[t] = 0.0
        sweeps[t] = 0


@ti.func
def _relax(
    cost: ti.template(),
    slope: ti.template(),
    goal: ti.template(),
    src: ti.template(),
    dst: ti.template(),
    changed_src: ti.template(),
    changed_dst: ti.template(),
    active: ti.template(),
    res: ti.template(),
    length: ti.template(),
    direction: ti.template(),
    tvals: ti.template(),
    sentinel: ti.f32,
    t: ti.i32,
    iy: ti.i32,
    ix: ti.i32,
) -> ti.i32:
    """One Jacobi update of cell (t, iy, ix): dst = min(src, candidates); flags, residual; 1 if changed."""
    H = src.shape[1]
    W = src.shape[2]
    K = tvals.shape[0]
    old = src[t, iy, ix]
    new = old
    if active[t] != 0 and goal[t, iy, ix] == 0 and cost[t, iy, ix] < ti.math.inf:
        # Skip the cell unless a neighbour changed in the previous sweep (exact: see module doc).
        need = False
        for k in ti.static(range(8)):
            jx = ix + _OFFSETS[k][0]
            jy = iy + _OFFSETS[k][1]
            if 0 <= jx < W and 0 <= jy < H:
                if changed_src[t, jy, jx] != 0:
                    need = True
        if need:
            # Neighbour values (the sentinel outside the tile: no path leaves it).
            nb = ti.Vector([sentinel] * 8, dt=ti.f32)
            for k in ti.static(range(8)):
                jx = ix + _OFFSETS[k][0]
                jy = iy + _OFFSETS[k][1]
                if 0 <= jx < W and 0 <= jy < H:
                    nb[k] = src[t, jy, jx]
            a = cost[t, iy, ix]
            sx = slope[t, iy, ix, 0]
            sy = slope[t, iy, ix, 1]
            best = old
            for k in ti.static(range(8)):
                pa = nb[k]
                pb = nb[(k + 1) % 8]
                if ti.min(pa, pb) < best:
                    for j in range(K):
                        tj = tvals[j]
                        sd = sx * direction[k, j, 0] + sy * direction[k, j, 1]
                        cand = length[k, j] * (a + sd * sd) + (1.0 - tj) * pa + tj * pb
                        best = ti.min(best, cand)
            new = best
    dst[t, iy, ix] = new
    changed_dst[t, iy, ix] = ti.u8(1) if new != old else ti.u8(0)
    changed = 0
    if new != old:
        changed = 1
        delta = ti.abs(new - old)
        if old >= sentinel:
            delta = ti.math.inf  # the front still reaches new cells
        ti.atomic_max(res[t], delta)
    return changed


@ti.kernel
def _sweep(
    cost: ti.types.ndarray(dtype=ti.f32, ndim=3),
    slope: ti.types.ndarray(dtype=ti.f32, ndim=4),
    goal: ti.types.ndarray(dtype=ti.u8, ndim=3),
    src: ti.types.ndarray(dtype=ti.f32, ndim=3),
    dst: ti.types.ndarray(dtype=ti.f32, ndim=3),
    changed_src: ti.types.ndarray(dtype=ti.u8, ndim=3),
    changed_dst: ti.types.ndarray(dtype=ti.u8, ndim=3),
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    res: ti.types.ndarray(dtype=ti.f32, ndim=1),
    length: ti.types.ndarray(dtype=ti.f32, ndim=2),
    direction: ti.types.ndarray(dtype=ti.f32, ndim=3),
    tvals: ti.types.ndarray(dtype=ti.f32, ndim=1),
    sentinel: ti.f32,
    row_src: ti.types.ndarray(dtype=ti.u8, ndim=2),
    row_dst: ti.types.ndarray(dtype=ti.u8, ndim=2),
    by_rows: ti.template(),
):
    if ti.static(by_rows):
        # CPU: a thread per row, the row walked serially (cheap index arithmetic, sequential access).
        # A row none of whose cells' neighbours changed (rows iy−1..iy+1 unchanged) is copied.
        H = src.shape[1]
        for t, iy in ti.ndrange(src.shape[0], H):
            # (Clamped row indices: Taichi's `and`/`or` do not short-circuit.)
            rows_changed = row_src[t, ti.max(iy - 1, 0)] | row_src[t, iy] | row_src[t, ti.min(iy + 1, H - 1)]
            need = active[t] != 0 and rows_changed != 0
            any_changed = 0
            if need:
                for ix in range(src.shape[2]):
                    any_changed |= _relax(
                        cost,
                        slope,
                        goal,
                        src,
                        dst,
                        changed_src,
                        changed_dst,
                        active,
                        res,
                        length,
                        direction,
                        tvals,
                        sentinel,
                        t,
                        iy,
                        ix,
                    )
            else:
                for ix in range(src.shape[2]):
                    dst[t, iy, ix] = src[t, iy, ix]
                    changed_dst[t, iy, ix] = ti.u8(0)
            row_dst[t, iy] = ti.u8(any_changed)
    else:
        # GPU: a thread per cell (row flags unused).
        for t, iy, ix in ti.ndrange(src.shape[0], src.shape[1], src.shape[2]):
            _relax(
                cost,
                slope,
                goal,
                src,
                dst,
                changed_src,
                changed_dst,
                active,
                res,
                length,
                direction,
                tvals,
                sentinel,
                t,
                iy,
                ix,
            )


@ti.kernel
def _finish_sweep(
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    res: ti.types.ndarray(dtype=ti.f32, ndim=1),
    sweeps: ti.types.ndarray(dtype=ti.i32, ndim=1),
    residual: ti.types.ndarray(dtype=ti.f32, ndim=1),
    tol: ti.f32,
    cap: ti.i32,
):
    for t in range(active.shape[0]):
        if active[t] != 0:
            sweeps[t] += 1
            residual[t] = res[t]
            if res[t] < tol or sweeps[t] >= cap:
                active[t] = 0
        res[t] = 0.0


@ti.kernel
def _count_active(active: ti.types.ndarray(dtype=ti.i32, ndim=1)) -> ti.i32:
    total = 0
    for t in range(active.shape[0]):
        total += active[t]
    return total


@ti.kernel
def _expose(
    phi: ti.types.ndarray(dtype=ti.f32, ndim=3), out: ti.types.ndarray(dtype=ti.f32, ndim=3), sentinel: ti.f32
):
    for t, iy, ix in ti.ndrange(phi.shape[0], phi.shape[1], phi.shape[2]):
        v = phi[t, iy, ix]
        out[t, iy, ix] = ti.math.inf if v >= 0.5 * sentinel else v


def solve(
    cost: Any,
    slope: Any,
    goal_mask: Any,
    *,
    resolution: float,
    samples: int,
    tol: float,
    max_sweeps: int | None,
) -> EikonalResult:
    """φ for a batch of tiles on the inputs' device (arguments validated by ``leap.api``).

    Args:
        cost: a(x) ≥ 1, shape (T, H, W), float32; +inf marks infeasible cells.
        slope: s(x) = sqrt(w_h)·∇h, shape (T, H, W, 2), float32.
        goal_mask: Cells with φ = 0, shape (T, H, W), bool.
        resolution: Cell size r [m].
        samples: K ≥ 2 interpolation samples per triangle edge.
        tol: Stop a tile when max |Δφ| < tol [m].
        max_sweeps: Sweep cap; ``None`` = 4·(H + W).

    Returns:
        ``EikonalResult``: φ (T, H, W) float32 of the inputs' kind/device (+inf unreachable),
        sweeps (T,) int64 and residual (T,) float64 on the host.
    """
    rt.ensure_arch(cost, slope, goal_mask)
    n_tiles, h, w = (int(s) for s in cost.shape)
    cap = default_max_sweeps(h, w) if max_sweeps is None else int(max_sweeps)
    sentinel = float(C.EIKONAL_SENTINEL)
    st = stencil(resolution, samples)
    length = rt.from_numpy(cost, st.length.astype(np.float32))
    direction = rt.from_numpy(cost, st.direction.astype(np.float32))
    tvals = rt.from_numpy(cost, st.t.astype(np.float32))

    cost, slope, goal = rt.contiguous(cost), rt.contiguous(slope), rt.as_u8(goal_mask)
    phi = [rt.empty(cost, (n_tiles, h, w), "float32") for _ in range(2)]
    changed = [rt.empty(cost, (n_tiles, h, w), "uint8") for _ in range(2)]
    rows = [rt.empty(cost, (n_tiles, h), "uint8") for _ in range(2)]  # any cell of the row changed
    active = rt.empty(cost, (n_tiles,), "int32")
    res = rt.empty(cost, (n_tiles,), "float32")
    sweeps = rt.empty(cost, (n_tiles,), "int32")
    residual = rt.full(cost, (n_tiles,), "float32", np.inf)
    out = rt.empty(cost, (n_tiles, h, w), "float32")
    if n_tiles == 0:
        return EikonalResult(phi=out, sweeps=np.zeros(0, np.int64), residual=np.zeros(0, np.float64))

    by_rows = rt.current_arch() == "cpu"
    _init(goal, phi[0], changed[0], active, res, sweeps, rows[0], sentinel)
    for s in range(cap):
        _sweep(
            cost,
            slope,
            goal,
            phi[0],
            phi[1],
            changed[0],
            changed[1],
            active,
            res,
            length,
            direction,
            tvals,
            sentinel,
            rows[0],
            rows[1],
            by_rows,
        )
        _finish_sweep(active, res, sweeps, residual, float(tol), cap)
        phi.reverse()
        changed.reverse()
        rows.reverse()
        if (s + 1) % CHECK_EVERY == 0 and _count_active(active) == 0:
            break
    _expose(phi[0], out, sentinel)
    rt.sync()

    sweeps_h = rt.to_host(sweeps).astype(np.int64)
    residual_h = rt.to_host(residual).astype(np.float64)
    unconverged = np.flatnonzero(residual_h >= tol)
    if unconverged.size:
        warnings.warn(
            f"eikonal (taichi): {unconverged.size} tile(s) hit max_sweeps={cap} before max |Δφ| < tol={tol} "
            f"(tiles {unconverged[:8].tolist()}, residuals {residual_h[unconverged[:8]].tolist()})",
            RuntimeWarning,
            stacklevel=3,
        )
    return EikonalResult(phi=out, sweeps=sweeps_h, residual=residual_h)
