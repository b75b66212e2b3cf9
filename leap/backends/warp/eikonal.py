"""Warp eikonal solver: Jacobi iteration of the 8-neighbour triangle update, batched over tiles (§4).

The operator is the reference's (``leap/backends/numpy/eikonal.py``; its stencil is the shared
``leap.eikonal_stencil``), in float32:

    φ_new(x) = min(φ(x), min over k = 0..7, t ∈ {0, 1/(K−1), …, 1} of
               |p|·a(x) + (s(x)·p)²/|p| + (1 − t)·φ(x + e_k) + t·φ(x + e_{k+1})),
    p = r·((1 − t)·e_k + t·e_{k+1}),

which is |p|·c(x, p/|p|) with c(x, d) = a(x) + (s(x)·d)². Goal cells hold φ = 0 (even on an
infeasible cell, as in the reference); infeasible cells (cost = +inf) and cells outside the tile
hold the sentinel (1e9, ``EIKONAL_SENTINEL``), exposed as +inf. The residual of a sweep is
max |Δφ| over the tile, +inf while the front still reaches new cells (as in the reference). The 8·K step vectors p, |p| and weights t are one small table built on the
host from the shared float64 stencil (``leap.eikonal_stencil.stencil``).

Exactly the reference's iterates, with two exact accelerations:

* a triangle whose two vertices are both ≥ the current best value is skipped — its candidate is
  that minimum plus a positive cost, so it cannot win (this also keeps sentinel-only mixtures, whose
  float32 rounding could dip a few ulp below 1e9, out of the iteration);
* a cell none of whose 3 × 3 neighbourhood changed in the previous sweep is not recomputed — its
  update would read the same inputs and return its current value (the active band of the Fast
  Iterative Method, without changing the Jacobi iterates).

Convergence is a per-tile device max-reduction (``wp.atomic_max``) of |Δφ| every sweep; a small
kernel then freezes every tile whose residual fell below ``tol`` (or that reached the cap), so
each tile stops after exactly the sweep count the reference would run. The host reads the
per-tile flags only every ``CHECK_EVERY`` sweeps, to stop launching once all tiles are frozen.
"""

from __future__ import annotations

import warnings
from typing import Any, Final

import numpy as np
import warp as wp

from leap import constants as C
from leap._arrays import is_torch
from leap.api import EikonalResult
from leap.backends.warp import runtime as rt
from leap.eikonal_stencil import NEIGHBOURS, default_max_sweeps, stencil

# Forward kernels only: no adjoints are generated or compiled (halves compile time and code size).
wp.set_module_options({"enable_backward": False})

__all__ = ["CHECK_EVERY", "solve"]

CHECK_EVERY: Final = 8
"""Sweeps between host reads of the per-tile convergence flags (each read synchronises)."""

# The 8 neighbour offsets e_k = (dx, dy) [cells] in angular order, e_8 = e_0 closing the fan.
_FAN: Final = np.concatenate([NEIGHBOURS, NEIGHBOURS[:1]]).astype(np.int32)


def _step_table(resolution: float, samples: int) -> np.ndarray:
    """The shared stencil as (8, K, 4) float32 rows (p_x [m], p_y [m], |p| [m], t)."""
    st = stencil(resolution, samples)
    t = np.broadcast_to(st.t, (8, samples))
    return np.concatenate([st.step, st.length[..., None], t[..., None]], axis=-1).astype(np.float32)


@wp.kernel
def _init_kernel(
    cost: wp.array3d(dtype=wp.float32),
    goal: wp.array3d(dtype=wp.uint8),
    sentinel: float,
    phi: wp.array3d(dtype=wp.float32),
    changed: wp.array3d(dtype=wp.uint8),
):
    """φ = 0 on goal cells (even infeasible ones, as the reference), the sentinel elsewhere.

    The goal cells count as changed (sentinel → 0), so the first sweep recomputes their
    neighbours only: every other cell sees sentinels alone and would keep the sentinel.
    """
    t, iy, ix = wp.tid()
    v = sentinel
    flag = wp.uint8(0)
    if goal[t, iy, ix] != wp.uint8(0):
        v = 0.0
        flag = wp.uint8(1)
    phi[t, iy, ix] = v
    changed[t, iy, ix] = flag


@wp.func
def _phi_at(phi: wp.array3d(dtype=wp.float32), t: int, iy: int, ix: int, sentinel: float) -> float:
    """φ of a cell, the sentinel outside the tile."""
    if iy < 0 or iy >= phi.shape[1] or ix < 0 or ix >= phi.shape[2]:
        return sentinel
    return phi[t, iy, ix]


@wp.kernel
def _sweep_kernel(
    phi_in: wp.array3d(dtype=wp.float32),
    changed_in: wp.array3d(dtype=wp.uint8),
    cost: wp.array3d(dtype=wp.float32),
    slope: wp.array4d(dtype=wp.float32),
    goal: wp.array3d(dtype=wp.uint8),
    fan: wp.array2d(dtype=wp.int32),
    steps: wp.array3d(dtype=wp.float32),
    samples: int,
    sentinel: float,
    active: wp.array(dtype=wp.int32),
    phi_out: wp.array3d(dtype=wp.float32),
    changed_out: wp.array3d(dtype=wp.uint8),
    residual: wp.array(dtype=wp.float32),
):
    t, iy, ix = wp.tid()
    old = phi_in[t, iy, ix]
    if active[t] == 0:
        phi_out[t, iy, ix] = old  # frozen tile: carry its final value into both buffers
        return
    n_rows = phi_in.shape[1]
    n_cols = phi_in.shape[2]
    # Recompute only if something in the 3 × 3 neighbourhood changed last sweep (exact skip).
    dirty = int(0)  # noqa: UP018, RUF046 (a mutable Warp variable, not a constant)
    for jy in range(wp.max(iy - 1, 0), wp.min(iy + 2, n_rows)):
        for jx in range(wp.max(ix - 1, 0), wp.min(ix + 2, n_cols)):
            if changed_in[t, jy, jx] != wp.uint8(0):
                dirty = 1
    a = cost[t, iy, ix]
    best = old
    if dirty == 1 and goal[t, iy, ix] == wp.uint8(0) and wp.isfinite(a):
        gx = slope[t, iy, ix, 0]
        gy = slope[t, iy, ix, 1]
        for k in range(8):
            phi0 = _phi_at(phi_in, t, iy + fan[k, 1], ix + fan[k, 0], sentinel)
            phi1 = _phi_at(phi_in, t, iy + fan[k + 1, 1], ix + fan[k + 1, 0], sentinel)
            if wp.min(phi0, phi1) < best:
                for j in range(samples):
                    px = steps[k, j, 0]
                    py = steps[k, j, 1]
                    norm = steps[k, j, 2]
                    w = steps[k, j, 3]
                    sp = gx * px + gy * py
                    # |p|·c(x, p/|p|) + (1 − t)·φ(x + e_k) + t·φ(x + e_{k+1})
                    cand = norm * a + sp * sp / norm + (1.0 - w) * phi0 + w * phi1
                    best = wp.min(best, cand)
    phi_out[t, iy, ix] = best
    if best != old:
        changed_out[t, iy, ix] = wp.uint8(1)
        delta = wp.abs(old - best)
        if old >= sentinel:
            delta = float(wp.inf)  # the front reached a new cell: not converged, whatever tol
        wp.atomic_max(residual, t, delta)
    else:
        changed_out[t, iy, ix] = wp.uint8(0)


@wp.kernel
def _finish_sweep_kernel(
    residual: wp.array(dtype=wp.float32),
    tol: float,
    max_sweeps: int,
    active: wp.array(dtype=wp.int32),
    sweeps: wp.array(dtype=wp.int32),
    last_residual: wp.array(dtype=wp.float32),
):
    """Count the sweep of each active tile; freeze it when max |Δφ| < tol or at the cap."""
    t = wp.tid()
    if active[t] != 0:
        r = residual[t]
        sweeps[t] = sweeps[t] + 1
        last_residual[t] = r
        if r < tol or sweeps[t] >= max_sweeps:
            active[t] = 0
    residual[t] = 0.0


@wp.kernel
def _expose_kernel(phi: wp.array3d(dtype=wp.float32), sentinel: float, out: wp.array3d(dtype=wp.float32)):
    """φ with the sentinel (anything ≥ sentinel/2: never a real cost) exposed as +inf."""
    t, iy, ix = wp.tid()
    v = phi[t, iy, ix]
    if v >= 0.5 * sentinel:
        v = float(wp.inf)
    out[t, iy, ix] = v


def solve(
    cost: Any,
    slope: Any,
    goal_mask: Any,
    *,
    resolution: float,
    samples: int = C.EIKONAL_SAMPLES,
    tol: float = C.EIKONAL_TOL,
    max_sweeps: int | None = None,
) -> EikonalResult:
    """Cost-to-go φ of every tile, iterated on the inputs' device until converged (§4).

    Arguments are assumed valid (``leap.api.Backend.eikonal_solve`` checks them).

    Args:
        cost: Isotropic cost a(x) ≥ 1, shape (T, H, W), float32; +inf marks infeasible cells.
        slope: s(x) = sqrt(w_h)·∇h(x), shape (T, H, W, 2), float32 (x, y components).
        goal_mask: Cells with φ = 0, shape (T, H, W), bool (pinned to 0 even where infeasible).
        resolution: Cell size r [m].
        samples: K ≥ 2 samples of t per triangle edge.
        tol: Convergence threshold on max |Δφ| [m].
        max_sweeps: Sweep cap; ``None`` = :func:`leap.eikonal_stencil.default_max_sweeps` (4·(H + W)).

    Returns:
        :class:`~leap.api.EikonalResult`: φ [m], shape (T, H, W), float32, same kind and device
        as ``cost`` (+inf where unreachable); sweeps (T,) int64 and residual (T,) float64 on the host.
    """
    device = rt.device_of(cost)
    n_tiles, n_rows, n_cols = (int(s) for s in cost.shape)
    cap = default_max_sweeps(n_rows, n_cols) if max_sweeps is None else int(max_sweeps)
    sentinel = float(C.EIKONAL_SENTINEL)
    phi_user = rt.empty_like_kind(cost, (n_tiles, n_rows, n_cols), np.float32)
    if n_tiles * n_rows * n_cols == 0:
        return EikonalResult(phi_user, np.zeros(n_tiles, np.int64), np.zeros(n_tiles, np.float64))

    def contiguous(x: Any) -> Any:
        return x.contiguous() if is_torch(x) else np.ascontiguousarray(x)

    shape = (n_tiles, n_rows, n_cols)
    with rt.stream_scope(cost):
        cost_wp = rt.wrap(contiguous(cost), wp.float32, device)
        slope_wp = rt.wrap(contiguous(slope), wp.float32, device)
        goal_wp = rt.wrap(contiguous(goal_mask), wp.uint8, device)
        fan = wp.array(_FAN, dtype=wp.int32, device=device)
        steps = wp.array(_step_table(resolution, samples), dtype=wp.float32, device=device)
        phi = [wp.empty(shape, dtype=wp.float32, device=device) for _ in range(2)]
        changed = [wp.empty(shape, dtype=wp.uint8, device=device) for _ in range(2)]
        active = wp.full(n_tiles, 1, dtype=wp.int32, device=device)
        sweeps = wp.zeros(n_tiles, dtype=wp.int32, device=device)
        residual = wp.zeros(n_tiles, dtype=wp.float32, device=device)
        last_residual = wp.zeros(n_tiles, dtype=wp.float32, device=device)

        rt.launch(_init_kernel, shape, [cost_wp, goal_wp, sentinel, phi[0], changed[0]], device)
        cur = 0
        for sweep in range(1, cap + 1):
            rt.launch(
                _sweep_kernel,
                shape,
                [
                    phi[cur],
                    changed[cur],
                    cost_wp,
                    slope_wp,
                    goal_wp,
                    fan,
                    steps,
                    int(samples),
                    sentinel,
                    active,
                    phi[1 - cur],
                    changed[1 - cur],
                    residual,
                ],
                device,
            )
            rt.launch(
                _finish_sweep_kernel,
                n_tiles,
                [residual, float(tol), cap, active, sweeps, last_residual],
                device,
            )
            cur = 1 - cur
            if sweep % CHECK_EVERY == 0 and not rt.to_host(active).any():
                break
        rt.launch(_expose_kernel, shape, [phi[cur], sentinel, rt.wrap(phi_user, wp.float32, device)], device)
        sweeps_host = rt.to_host(sweeps).astype(np.int64)
        residual_host = rt.to_host(last_residual).astype(np.float64)
    unconverged = np.flatnonzero(residual_host >= tol)
    if unconverged.size:
        warnings.warn(
            f"eikonal: {unconverged.size} tile(s) hit max_sweeps={cap} before max |Δφ| < tol={tol} "
            f"(tiles {unconverged[:8].tolist()}, residuals {residual_host[unconverged[:8]].tolist()})",
            RuntimeWarning,
            stacklevel=3,
        )
    return EikonalResult(phi_user, sweeps_host, residual_host)
