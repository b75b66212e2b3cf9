"""NumPy reference of the cost-to-go φ (SPEC §4): Jacobi iteration of the 8-neighbour triangle update.

φ solves the anisotropic eikonal (Hamilton–Jacobi–Bellman) equation

    min_d [c(x, d) + ∇φ(x)·d] = 0,   φ = 0 on the goal,   c(x, d) = a(x) + (s(x)·d)²,

with a(x) = ``cost`` (≥ 1, +inf on infeasible cells) and s(x) = ``slope`` = sqrt(w_h)·∇h(x).

The discrete operator is the semi-Lagrangian 8-neighbour triangle update (Tsitsiklis 1995;
Sethian–Vladimirsky 2003). Around each cell the eight neighbour offsets e_0..e_7 are taken in
angular order (counter-clockwise from +x) and split the plane into eight triangles
(x, x + e_k, x + e_{k+1}). A step p = r·((1 − t)·e_k + t·e_{k+1}) leaves x towards a point on the
far edge of triangle k, where φ is linearly interpolated:

    φ_new(x) = min(φ(x),  min_{k = 0..7, t ∈ {0, 1/(K−1), ..., 1}}
                   |p|·c(x, p/|p|) + (1 − t)·φ(x + e_k) + t·φ(x + e_{k+1})).

The running cost |p|·c(x, p/|p|) is evaluated at the cell being updated (x). K fixed samples of t
keep every backend computing the same function (K = 2 is plain 8-neighbour Dijkstra).

Iteration is **Jacobi**: every cell is updated from the previous iterate, starting from the
finite sentinel ``EIKONAL_SENTINEL`` = 1e9 everywhere except the goal (0). The iterate decreases
monotonically to the fixed point; a tile stops when max |Δφ| < ``tol`` or after ``max_sweeps``.

Conventions (decisions where the spec is silent, also in ``docs/eikonal.md``):

* Neighbours outside the tile are +inf (the sentinel): no path leaves the tile.
* Infeasible cells (cost = +inf) keep the sentinel, so they are never entered; they are exposed
  as +inf, as are feasible cells not connected to the goal.
* Goal cells are pinned to φ = 0 even when their cost is +inf (a goal placed on an obstacle is a
  terrain bug, but φ stays well defined: neighbouring feasible cells can still reach it).
* Inside the iteration the sentinel stands in for +inf, since (1 − t)·inf at t = 1 is NaN. A
  candidate that interpolates towards a sentinel neighbour with weight ≥ 1/(K − 1) is ≥ 1e9/(K − 1)
  and never beats the pure-vertex candidate of a reachable neighbour, so reachable values are
  exact and unreachable cells stay exactly at the sentinel.
* The default sweep cap is ``4·(H + W)`` (:func:`default_max_sweeps`): the Jacobi front advances
  one cell per sweep, so a tile converges in about (longest shortest path, in cells) sweeps plus a
  few for the interpolation to settle; 4·(H + W) leaves room for winding paths. A tile that hits
  the cap unconverged is reported (``sweeps == cap``, ``residual ≥ tol``) with a RuntimeWarning.
* The residual of a sweep is max |Δφ| over the tile; it is +inf while the sweep still reaches
  new cells (a cell leaving the sentinel), so "converged" means the front has stopped *and* the
  values have settled.

Speed: a sweep recomputes only the cells with a neighbour that changed in the previous sweep
(dense when they are many). This is exact — every iterate, sweep count and residual is
bit-identical to full Jacobi sweeps — and makes the reference practical at the native
resolution (a 640 × 400 tile with walls: 555 sweeps, 6.7 s on a 2-core CPU).

Memory: the running costs |p|·c of all 8·K steps are precomputed per cell in float64
(8·K·8 B = 576 B per cell for K = 9; 147 MB for one 640 × 400 tile). Tiles are solved in chunks
so that this table stays under ``_CHUNK_BYTES``; tiles within a chunk are vectorised together and
each stops on its own.
"""

from __future__ import annotations

import warnings

import numpy as np

from leap import constants as C
from leap.api import EikonalResult
from leap.eikonal_stencil import NEIGHBOURS, Stencil, default_max_sweeps, stencil

__all__ = ["solve"]

_CHUNK_BYTES = 256 * 2**20
"""Upper bound on the float64 running-cost table of one chunk of tiles [bytes]."""
_DENSE_FRACTION = 0.25
"""Above this fraction of cells to recompute, a sweep updates every cell (same result)."""


def _running_costs(cost: np.ndarray, slope: np.ndarray, st: Stencil) -> np.ndarray:
    """|p_kj|·c(x, p_kj/|p_kj|) for every cell and step, evaluated at the cell x being updated.

    Args:
        cost: a(x), shape (T, H, W), float64 (+inf on infeasible cells).
        slope: s(x), shape (T, H, W, 2), float64.
        st: The stencil.

    Returns:
        Running costs [m-equivalent], shape (8, K, T, H, W), float64 (+inf where cost is +inf).
    """
    d = st.direction  # (8, K, 2)
    # s·d for every step: (8, K, T, H, W)
    s_dot_d = (
        d[..., 0, None, None, None] * slope[None, None, ..., 0]
        + d[..., 1, None, None, None] * slope[None, None, ..., 1]
    )
    # |p| · c(x, d) with c = a + (s·d)²
    return st.length[..., None, None, None] * (cost[None, None] + s_dot_d**2)


def _pad(phi: np.ndarray) -> np.ndarray:
    """φ with a one-cell border of the sentinel: neighbours outside the tile read +inf."""
    n_tiles, h, w = phi.shape
    padded = np.full((n_tiles, h + 2, w + 2), C.EIKONAL_SENTINEL)
    padded[:, 1:-1, 1:-1] = phi
    return padded


def _sweep(phi: np.ndarray, run_cost: np.ndarray, st: Stencil, goal: np.ndarray) -> np.ndarray:
    """One Jacobi sweep of the triangle update on every cell of a batch of tiles.

    Args:
        phi: Current iterate, shape (T, H, W), float64, sentinel for "not reached".
        run_cost: Running costs from :func:`_running_costs`, shape (8, K, T, H, W), float64.
        st: The stencil.
        goal: Goal cells, shape (T, H, W), bool (pinned to 0).

    Returns:
        The next iterate, shape (T, H, W), float64.
    """
    _, h, w = phi.shape
    padded = _pad(phi)
    # neighbour[k][:, iy, ix] = φ at (ix, iy) + e_k
    neighbour = [padded[:, 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dx, dy in NEIGHBOURS]
    t = st.t[:, None, None, None]  # (K, 1, 1, 1), broadcast over (T, H, W)
    new = phi.copy()
    for k in range(8):
        phi_a, phi_b = neighbour[k], neighbour[(k + 1) % 8]
        # candidate_j = |p_kj|·c(x, d_kj) + (1 − t_j)·φ(x + e_k) + t_j·φ(x + e_{k+1}),   shape (K, T, H, W)
        candidate = run_cost[k] + (1.0 - t) * phi_a + t * phi_b
        np.minimum(new, candidate.min(axis=0), out=new)
    new[goal] = 0.0
    return new


def _sweep_cells(phi: np.ndarray, run_cost: np.ndarray, st: Stencil, todo: np.ndarray) -> np.ndarray:
    """The same sweep on the cells of ``todo`` only (bit-identical to :func:`_sweep` there).

    Args:
        phi: Current iterate, shape (T, H, W), float64.
        run_cost: Running costs, shape (8, K, T, H, W), float64.
        st: The stencil.
        todo: Cells to update, shape (T, H, W), bool (no goal cells).

    Returns:
        The next iterate, shape (T, H, W), float64 (a copy of ``phi`` outside ``todo``).
    """
    ti, iy, ix = np.nonzero(todo)
    padded = _pad(phi)
    neighbour = [padded[ti, iy + 1 + dy, ix + 1 + dx] for dx, dy in NEIGHBOURS]  # 8 × (n,)
    t = st.t[:, None]  # (K, 1), broadcast over the n cells
    best = phi[ti, iy, ix]
    for k in range(8):
        phi_a, phi_b = neighbour[k], neighbour[(k + 1) % 8]
        candidate = run_cost[k][:, ti, iy, ix] + (1.0 - t) * phi_a + t * phi_b  # (K, n), as in _sweep
        np.minimum(best, candidate.min(axis=0), out=best)
    new = phi.copy()
    new[ti, iy, ix] = best
    return new


def _touching(changed: np.ndarray) -> np.ndarray:
    """Cells with a changed cell in their 3×3 neighbourhood, shape (T, H, W), bool."""
    _, h, w = changed.shape
    padded = np.pad(changed, ((0, 0), (1, 1), (1, 1)))
    out = changed.copy()
    for dx, dy in NEIGHBOURS:
        out |= padded[:, 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
    return out


def _solve_chunk(
    cost: np.ndarray, slope: np.ndarray, goal: np.ndarray, st: Stencil, tol: float, max_sweeps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobi iteration for a chunk of tiles; each tile stops on its own (see :func:`solve`).

    Acceleration that keeps every iterate bit-identical to full Jacobi sweeps: a cell none of
    whose 8 neighbours changed in the last sweep would recompute exactly its current value
    (its candidates are unchanged, and its value is already their minimum), so only the cells
    touching a change are recomputed. The sweep is dense while they are many
    (> ``_DENSE_FRACTION``), gathered otherwise (a band along the moving front).
    """
    n_tiles = cost.shape[0]
    run_cost = _running_costs(cost, slope, st)
    feasible = np.isfinite(cost)
    phi = np.full(cost.shape, C.EIKONAL_SENTINEL)
    phi[goal] = 0.0
    sweeps = np.zeros(n_tiles, np.int64)
    residual = np.full(n_tiles, np.inf)
    running = np.ones(n_tiles, bool)
    changed = goal.copy()  # the goal cells "changed" from the sentinel to 0
    while running.any():
        todo = _touching(changed) & feasible & ~goal & running[:, None, None]
        if todo.mean() > _DENSE_FRACTION:
            new = np.where(running[:, None, None], _sweep(phi, run_cost, st, goal), phi)
        else:
            new = _sweep_cells(phi, run_cost, st, todo)
        # max |Δφ| per tile; +inf while the front still reaches new cells (sentinel → finite).
        delta = np.where((phi >= C.EIKONAL_SENTINEL) & (new < C.EIKONAL_SENTINEL), np.inf, np.abs(phi - new))
        res = delta.reshape(n_tiles, -1).max(axis=1, initial=0.0)
        changed = new != phi
        phi = new
        sweeps[running] += 1
        residual[running] = res[running]
        running &= (residual >= tol) & (sweeps < max_sweeps)
    return phi, sweeps, residual


def solve(
    cost: np.ndarray,
    slope: np.ndarray,
    goal_mask: np.ndarray,
    *,
    resolution: float,
    samples: int = C.EIKONAL_SAMPLES,
    tol: float = C.EIKONAL_TOL,
    max_sweeps: int | None = None,
) -> EikonalResult:
    """Cost-to-go φ by Jacobi iteration of the 8-neighbour triangle update (§4).

    Arguments are assumed valid (``leap.api.Backend.eikonal_solve`` validates them).

    Args:
        cost: Isotropic cost a(x) ≥ 1, shape (T, H, W), float32; +inf marks infeasible cells.
        slope: s(x) = sqrt(w_h)·∇h(x), shape (T, H, W, 2), float32, (x, y) components, finite.
        goal_mask: Cells with φ = 0, shape (T, H, W), bool.
        resolution: Cell size r [m], > 0.
        samples: K ≥ 2 samples of t per triangle edge.
        tol: Stop a tile when max |Δφ| < tol [m].
        max_sweeps: Sweep cap per tile; ``None`` = :func:`default_max_sweeps` (4·(H + W)).

    Returns:
        ``EikonalResult(phi, sweeps, residual)``: φ [m-equivalent], shape (T, H, W), float32,
        +inf on infeasible or unreachable cells; sweeps run per tile, shape (T,), int64; final
        max |Δφ| per tile [m], shape (T,), float64 (+inf if the last sweep still reached new cells).
    """
    cost64 = np.asarray(cost, np.float64)
    slope64 = np.asarray(slope, np.float64)
    goal = np.asarray(goal_mask, bool)
    n_tiles, h, w = cost64.shape
    cap = default_max_sweeps(h, w) if max_sweeps is None else int(max_sweeps)
    st = stencil(resolution, samples)

    phi = np.empty((n_tiles, h, w), np.float64)
    sweeps = np.zeros(n_tiles, np.int64)
    residual = np.zeros(n_tiles, np.float64)
    per_tile = 8 * samples * h * w * 8  # bytes of the running-cost table of one tile
    chunk = max(1, _CHUNK_BYTES // max(per_tile, 1))
    for lo in range(0, n_tiles, chunk):
        sl = slice(lo, lo + chunk)
        phi[sl], sweeps[sl], residual[sl] = _solve_chunk(cost64[sl], slope64[sl], goal[sl], st, tol, cap)

    unconverged = np.flatnonzero(residual >= tol)
    if unconverged.size:
        warnings.warn(
            f"eikonal: {unconverged.size} tile(s) hit max_sweeps={cap} before max |Δφ| < tol={tol} "
            f"(tiles {unconverged[:8].tolist()}, residuals {residual[unconverged[:8]].tolist()})",
            RuntimeWarning,
            stacklevel=2,
        )
    out = np.where(phi >= 0.5 * C.EIKONAL_SENTINEL, np.inf, phi).astype(np.float32)
    return EikonalResult(phi=out, sweeps=sweeps, residual=residual)
