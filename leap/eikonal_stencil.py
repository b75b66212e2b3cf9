"""The stencil of the 8-neighbour triangle update of the cost-to-go φ (SPEC §4), for every backend.

Around each cell the eight neighbour offsets e_0..e_7 (:data:`NEIGHBOURS`) are taken in angular
order (counter-clockwise from +x) and split the plane into eight triangles (x, x + e_k, x + e_{k+1}).
The update takes the minimum over the steps p_kj = r·((1 − t_j)·e_k + t_j·e_{k+1}),
t_j = j/(K − 1), of |p|·c(x, p/|p|) + (1 − t_j)·φ(x + e_k) + t_j·φ(x + e_{k+1}); the operator and
its conventions are documented with the reference solver (``leap/backends/numpy/eikonal.py``).

This module holds what every eikonal backend and the chain tracer (``leap/terrain/chain.py``) share,
so that none of them reads it from another backend: the neighbour offsets, the step table
(:func:`stencil`, computed once on the host in float64), the default sweep cap
(:func:`default_max_sweeps`) and the minimising step at some cells of a solved tile
(:func:`best_step`, a host-side NumPy query).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from leap import constants as C

__all__ = ["NEIGHBOURS", "Stencil", "Step", "best_step", "default_max_sweeps", "stencil"]

NEIGHBOURS = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], dtype=np.int64)
"""The 8 neighbour offsets e_k = (dx, dy) [cells], in angular order (counter-clockwise from +x).

Triangle k is spanned by e_k and e_{(k+1) mod 8}. A neighbour (dx, dy) of cell (ix, iy) is
``phi[iy + dy, ix + dx]``.
"""


class Stencil(NamedTuple):
    """The fixed steps of the triangle update at one resolution (§4).

    Attributes:
        t: Interpolation parameters t_j = j/(K − 1), shape (K,), float64.
        step: Step vectors p_kj = r·((1 − t_j)·e_k + t_j·e_{k+1}) [m], shape (8, K, 2), float64,
            (x, y) components.
        length: |p_kj| [m], shape (8, K), float64.
        direction: Unit directions p_kj/|p_kj|, shape (8, K, 2), float64.
    """

    t: np.ndarray
    step: np.ndarray
    length: np.ndarray
    direction: np.ndarray


@functools.lru_cache(maxsize=64)
def stencil(resolution: float, samples: int) -> Stencil:
    """The 8·K steps of the triangle update for cell size ``resolution`` [m] and K = ``samples``.

    Cached per (resolution, samples) — a traced chain asks for it at every step — so its arrays are
    read-only.
    """
    t = np.linspace(0.0, 1.0, samples)
    e = NEIGHBOURS.astype(np.float64)
    e_next = np.roll(e, -1, axis=0)  # e_{k+1}, with e_8 = e_0
    step = resolution * ((1.0 - t)[None, :, None] * e[:, None, :] + t[None, :, None] * e_next[:, None, :])
    length = np.linalg.norm(step, axis=-1)
    out = Stencil(t=t, step=step, length=length, direction=step / length[..., None])
    for a in out:
        a.setflags(write=False)
    return out


def default_max_sweeps(height: int, width: int) -> int:
    """The default Jacobi sweep cap for an (H, W) tile: 4·(H + W).

    The Jacobi front advances at least one cell per sweep, so a tile converges in about (longest
    shortest path, in cells) sweeps plus a few for the interpolation to settle; 4·(H + W) (4160 at
    640 × 400) leaves room for winding paths around walls.
    """
    return 4 * (int(height) + int(width))


class Step(NamedTuple):
    """The minimising step of the triangle update at some cells (§4, §5).

    Attributes:
        value: min over (k, t) of |p|·c(x, p/|p|) + (1 − t)·φ(x + e_k) + t·φ(x + e_{k+1}) [m],
            shape (N,), float64; +inf where no neighbour is reachable.
        k: Minimising triangle index (into :data:`NEIGHBOURS`), shape (N,), int64; −1 where
            ``value`` is +inf.
        t: Minimising interpolation parameter, shape (N,), float64 (0 where ``value`` is +inf).
        step: The minimising step p [m], shape (N, 2), float64, (x, y); 0 where ``value`` is +inf.
    """

    value: np.ndarray
    k: np.ndarray
    t: np.ndarray
    step: np.ndarray


def best_step(
    phi: np.ndarray,
    cost: np.ndarray,
    slope: np.ndarray,
    cells: np.ndarray,
    *,
    resolution: float,
    samples: int = C.EIKONAL_SAMPLES,
    prefer: np.ndarray | None = None,
    tie_rtol: float = 1e-6,
) -> Step:
    """The minimising (k, t) of the triangle update at the given cells of one tile (§5).

    This is the optimal travel direction argmin_d [c(x, d) + ∇φ·d] as the scheme discretises it
    (not −∇φ, which is wrong under anisotropy). At a converged φ, ``value`` equals φ(x) within
    the solver tolerance on reachable non-goal cells.

    Ties matter where the metric is not convex: there the optimum is a zig-zag between two
    mirrored directions of equal value (φ is flat across the zig-zag wedge). Candidates within
    ``tie_rtol``·max(1, value) of the minimum count as tied; with ``prefer`` the tied step most
    aligned with it is returned (e.g. the direction to the goal, so a traced path zig-zags around
    the straight line instead of running to the edge of the wedge), otherwise the first in
    (k, t) order.

    Args:
        phi: Cost-to-go of one tile [m], shape (H, W), float32 or float64, +inf where unreachable.
        cost: a(x), shape (H, W), float32 (+inf on infeasible cells).
        slope: s(x), shape (H, W, 2), float32.
        cells: Cell indices (ix, iy) to evaluate, shape (N, 2), integer, inside the tile.
        resolution: Cell size r [m], > 0.
        samples: K ≥ 2, as used by the solver.
        prefer: Optional tie-break direction per cell, shape (N, 2) (need not be unit).
        tie_rtol: Relative tolerance defining ties, ≥ 0.

    Returns:
        A :class:`Step` with per-cell value, k, t and step vector.
    """
    # Gather first, convert after: the fields are indexed at N cells and their 8 neighbours only, so
    # a query costs O(N), not a float64 copy of the whole tile (a traced chain asks one cell per step).
    phi = np.asarray(phi)
    h, w = phi.shape
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    n = cells.shape[0]
    if n and (cells.min() < 0 or cells[:, 0].max() >= w or cells[:, 1].max() >= h):
        raise ValueError(f"cells must be (ix, iy) indices inside the ({h}, {w}) tile")
    st = stencil(resolution, samples)
    ix, iy = cells[:, 0], cells[:, 1]
    a = np.asarray(cost)[iy, ix].astype(np.float64)  # (N,)
    s = np.asarray(slope)[iy, ix].astype(np.float64)  # (N, 2)
    # Running cost |p|·(a + (s·d)²) for every step: (8, K, N)
    s_dot_d = st.direction[..., None, 0] * s[:, 0] + st.direction[..., None, 1] * s[:, 1]
    run_cost = st.length[..., None] * (a + s_dot_d**2)
    # φ at the 8 neighbours with the sentinel for +inf and outside the tile: (8, N)
    nx, ny = ix + NEIGHBOURS[:, 0, None], iy + NEIGHBOURS[:, 1, None]
    inside = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
    phi_nb = phi[np.clip(ny, 0, h - 1), np.clip(nx, 0, w - 1)].astype(np.float64)
    phi_nb = np.where(inside & np.isfinite(phi_nb), phi_nb, C.EIKONAL_SENTINEL)
    phi_a, phi_b = phi_nb[:, None, :], np.roll(phi_nb, -1, axis=0)[:, None, :]
    t = st.t[None, :, None]
    candidate = (run_cost + (1.0 - t) * phi_a + t * phi_b).reshape(8 * samples, n)  # (8·K, N)
    value = candidate.min(axis=0, initial=np.inf)
    if prefer is None:
        best = np.argmin(candidate, axis=0) if n else np.zeros(0, np.int64)
    else:
        prefer = np.asarray(prefer, np.float64).reshape(n, 2)
        tied = candidate <= value + tie_rtol * np.maximum(1.0, value)
        steps = st.step.reshape(8 * samples, 2)
        # cos of the angle between each step and the preferred direction; −inf where not tied
        align = (steps @ prefer.T) / (
            st.length.reshape(-1, 1) * np.maximum(np.linalg.norm(prefer, axis=1), 1e-300)
        )
        best = np.argmax(np.where(tied, align, -np.inf), axis=0)
    value = candidate[best, np.arange(n)]
    k, j = np.divmod(best, samples)
    reachable = value < 0.5 * C.EIKONAL_SENTINEL
    return Step(
        value=np.where(reachable, value, np.inf),
        k=np.where(reachable, k, -1),
        t=np.where(reachable, st.t[j], 0.0),
        step=np.where(reachable[:, None], st.step[k, j], 0.0),
    )
