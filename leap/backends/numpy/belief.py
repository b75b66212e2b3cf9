"""Belief maps, the NumPy reference (SPEC §8): world-aligned grids of decayed statistics.

Each environment keeps, per scale, an L × L grid of world cells (``BeliefState``, ``leap/api.py``).
Stored cell ``[iy, ix]`` is world cell ``origin + (ix, iy)``; world cell (cx, cy) covers
x ∈ [cx·r, (cx+1)·r), y ∈ [cy·r, (cy+1)·r) (§1), so a world point p lies in world cell
``floor(p / r)`` and in stored cell ``floor(p / r) − origin``. The grid is kept centred on the agent:
its world cell sits in stored cell ``L // 2`` on both axes, i.e. ``origin = floor(agent_xy / r) − L // 2``.

Per cell five decayed sufficient statistics are stored, channels ``(n, S1, S2, G, V)``:

* n  — point weight (how many terrain points fell here, decayed and diffused),
* S1 — Σ z of those points [m],  S2 — Σ z² [m²] (world heights),
* G  — goal-ray hits on the goal sphere,  V — agent visits.

One control step (:func:`update`), in the order of §8:

1. **scroll** by whole cells so the agent is in the centre cell; cells scrolled in start empty;
2. **decay** all five statistics: X ← α·X;
3. **diffuse** n, S1, S2 once: X ← X + λ·Δ₄X, with Δ₄ the 5-point Laplacian and a zero-flux
   (Neumann) boundary — a missing neighbour exchanges nothing, so Σn is conserved;
4. **scatter** terrain points: n += 1, S1 += z, S2 += z² in the cell containing the point's xy;
5. G += 1 in the cell of each goal-ray hit on the sphere;
6. V += 1 in the agent's cell.

Points outside the grid (and non-finite points) are dropped.

The yaw-aligned view (:func:`view`) samples V × V cells around the agent and exposes
(μ̂, σ̂, n_c, n_g, n_v): the height posterior under κ0 = 1 pseudo-observation of flat ground at foot
level z_t with σ0 = 1 m (§8), relative to z_t, plus the three raw decayed counts.

The state is float32 (as in every backend); this reference computes each step in float64 and
rounds the result to float32 once, when it is stored.
"""

from __future__ import annotations

import numpy as np

from leap import constants as C
from leap.api import BeliefState

__all__ = ["exposure", "reset", "update", "view", "view_cell_centres", "world_cell"]

# Channel indices of BeliefState.stats (constants.BELIEF_STATS order).
N, S1, S2, G, V = range(5)


def world_cell(xy: np.ndarray, resolution: float) -> np.ndarray:
    """World cell index containing each point: ``floor(xy / r)``.

    Args:
        xy: World positions [m], shape (..., 2), any float dtype, finite.
        resolution: Cell size r [m].

    Returns:
        Cell indices (cx, cy), shape (..., 2), int64.
    """
    return np.floor(np.asarray(xy, np.float64) / resolution).astype(np.int64)


def _centred_origin(agent_xy: np.ndarray, scale: C.BeliefScale) -> np.ndarray:
    """Origin that puts the agent's world cell in stored cell ``L // 2`` (per axis), shape (N, 2), int64."""
    return world_cell(agent_xy, scale.resolution) - scale.grid // 2


def reset(state: BeliefState, mask: np.ndarray, agent_xy: np.ndarray) -> None:
    """Empty the grids of the masked environments and centre them on their agents (in place).

    Args:
        state: Belief state of N environments (``stats`` (N, 5, L, L) float32, ``origin`` (N, 2) int32).
        mask: Environments to reset, shape (N,), bool.
        agent_xy: Agent body-centre positions in the world frame [m], shape (N, 2), float32.
    """
    mask = np.asarray(mask, bool)
    state.stats[mask] = 0.0
    state.origin[mask] = _centred_origin(agent_xy[mask], state.scale).astype(np.int32)


# ------------------------------------------------------------------------------------------------
# The steps of one update (§8), each on float64 grids of one environment, shape (5, L, L)
# ------------------------------------------------------------------------------------------------
def _scroll(grid: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Move the grid's window by ``shift`` = (dx, dy) whole cells, keeping cells attached to the world.

    The new stored cell [iy, ix] is the old stored cell [iy + dy, ix + dx]; cells with no old
    counterpart (scrolled in) are zero (no evidence).

    Args:
        grid: Statistics, shape (C, L, L).
        shift: new_origin − old_origin (dx, dy) [cells], ints.

    Returns:
        The scrolled grid, shape (C, L, L).
    """
    L = grid.shape[-1]
    dx, dy = int(shift[0]), int(shift[1])
    out = np.zeros_like(grid)
    if abs(dx) >= L or abs(dy) >= L:
        return out
    # Destination rows [y0, y1) read source rows [y0 + dy, y1 + dy); likewise columns.
    y0, y1 = max(0, -dy), min(L, L - dy)
    x0, x1 = max(0, -dx), min(L, L - dx)
    out[:, y0:y1, x0:x1] = grid[:, y0 + dy : y1 + dy, x0 + dx : x1 + dx]
    return out


def _laplacian_zero_flux(x: np.ndarray) -> np.ndarray:
    """5-point Laplacian Δ₄x with a zero-flux (Neumann) boundary, over the last two axes.

    Δ₄x[i, j] = Σ over the 4 neighbours (x[nb] − x[i, j]), where a neighbour outside the grid is
    replaced by the cell itself (so it contributes 0): the fluxes cancel in pairs and Σ Δ₄x = 0.
    """
    padded = np.pad(x, [(0, 0)] * (x.ndim - 2) + [(1, 1), (1, 1)], mode="edge")
    return (
        padded[..., :-2, 1:-1]
        + padded[..., 2:, 1:-1]
        + padded[..., 1:-1, :-2]
        + padded[..., 1:-1, 2:]
        - 4.0 * x
    )


def _stored_cells(
    xy: np.ndarray, origin: np.ndarray, scale: C.BeliefScale
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stored cells (ix, iy) of world points, and which of them are finite and inside the grid.

    Args:
        xy: World positions [m], shape (K, 2), float (may hold ±inf).
        origin: World cell of stored cell [0, 0], shape (2,), ints.
        scale: The belief scale.

    Returns:
        ``(ix, iy, inside)``, each shape (K,): int64 indices (valid where ``inside``) and bool.
    """
    xy = np.asarray(xy, np.float64)
    finite = np.isfinite(xy).all(axis=-1)
    cell = np.floor(np.where(finite[:, None], xy, 0.0) / scale.resolution) - origin  # float64, exact ints
    inside = finite & (cell >= 0).all(axis=-1) & (cell < scale.grid).all(axis=-1)
    cell = np.where(inside[:, None], cell, 0).astype(np.int64)
    return cell[:, 0], cell[:, 1], inside


def update(
    state: BeliefState,
    agent_xy: np.ndarray,
    points: np.ndarray,
    point_mask: np.ndarray,
    goal_points: np.ndarray,
    goal_mask: np.ndarray,
) -> None:
    """One control step of every environment's grid, in place, in the order of §8.

    Args:
        state: Belief state of N environments (modified in place).
        agent_xy: Agent body-centre positions in the world frame [m], shape (N, 2), float32.
        points: Terrain hit points in the world frame [m], shape (N, P, 3), float32 (±inf allowed
            where masked out; unmasked non-finite points are dropped like points outside the grid).
        point_mask: Which points are real hits, shape (N, P), bool.
        goal_points: Goal-ray hit points on the sphere in the world frame [m], shape (N, Q, 3), float32.
        goal_mask: Which goal points are real, shape (N, Q), bool.
    """
    scale = state.scale
    new_origin = _centred_origin(agent_xy, scale)
    for n in range(state.num_envs):
        grid = state.stats[n].astype(np.float64)  # (5, L, L)

        # 1. scroll so that the agent's cell is stored cell L // 2.
        grid = _scroll(grid, new_origin[n] - state.origin[n])
        origin = new_origin[n]

        # 2. decay all five statistics: X ← α·X.
        grid *= scale.decay

        # 3. one diffusion step on n, S1, S2: X ← X + λ·Δ₄X (zero flux).
        grid[N : S2 + 1] += scale.diffusion * _laplacian_zero_flux(grid[N : S2 + 1])

        # 4. scatter this step's terrain points into the cells containing their xy.
        pts = np.asarray(points[n][point_mask[n]], np.float64)  # (P', 3)
        pts = pts[np.isfinite(pts).all(axis=-1)]  # a non-finite point is no hit
        ix, iy, inside = _stored_cells(pts[:, :2], origin, scale)
        z = pts[inside, 2]
        np.add.at(grid[N], (iy[inside], ix[inside]), 1.0)
        np.add.at(grid[S1], (iy[inside], ix[inside]), z)
        np.add.at(grid[S2], (iy[inside], ix[inside]), z * z)

        # 5. G += 1 in the cell of each goal-ray hit on the sphere.
        gpts = np.asarray(goal_points[n][goal_mask[n]], np.float64)
        ix, iy, inside = _stored_cells(gpts[:, :2], origin, scale)
        np.add.at(grid[G], (iy[inside], ix[inside]), 1.0)

        # 6. V += 1 in the agent's cell (stored cell L // 2 by construction of the scroll).
        ax, ay = world_cell(agent_xy[n], scale.resolution) - origin
        grid[V, ay, ax] += 1.0

        state.stats[n] = grid.astype(np.float32)
        state.origin[n] = origin.astype(np.int32)


# ------------------------------------------------------------------------------------------------
# The yaw-aligned view and the exposure
# ------------------------------------------------------------------------------------------------
def view_cell_centres(agent_xy: np.ndarray, yaw: np.ndarray, scale: C.BeliefScale) -> np.ndarray:
    """World xy of the centre of every view cell (§8), float64.

    View cell (i, j) is centred at body-yaw-frame offset (a, b) = ((i − (V−1)/2)·r, (j − (V−1)/2)·r)
    — i along the heading, j to the left — i.e. at agent_xy + R(ψ)·(a, b) with
    R(ψ) = [[cos ψ, −sin ψ], [sin ψ, cos ψ]].

    Args:
        agent_xy: Agent positions [m], shape (N, 2).
        yaw: Body yaw ψ [rad], shape (N,).
        scale: The belief scale (r, V).

    Returns:
        Centres [m], shape (N, V, V, 2), float64, indexed ``[n, i, j, (x, y)]``.
    """
    v, r = scale.view, scale.resolution
    offset = (np.arange(v, dtype=np.float64) - (v - 1) / 2) * r  # (V,)
    a, b = offset[:, None], offset[None, :]  # along heading (i), to the left (j)
    c = np.cos(np.asarray(yaw, np.float64))[:, None, None]
    s = np.sin(np.asarray(yaw, np.float64))[:, None, None]
    agent = np.asarray(agent_xy, np.float64)
    x = agent[:, 0, None, None] + c * a - s * b
    y = agent[:, 1, None, None] + s * a + c * b
    return np.stack([x, y], axis=-1)


def exposure(stats: np.ndarray, foot_z: np.ndarray) -> np.ndarray:
    """Exposed channels (μ̂, σ̂, n_c, n_g, n_v) of cells with statistics (n, S1, S2, G, V) (§8).

    With κ0 pseudo-observations of flat ground at foot level z_t and prior σ0,
    μ = (κ0·z_t + S1)/(κ0 + n), σ̂² = max(0, (κ0·(z_t² + σ0²) + S2)/(κ0 + n) − μ²), μ̂ = μ − z_t.
    It is evaluated relative to foot level, which is the same algebra with less cancellation:
    S1' = S1 − n·z_t, S2' = S2 − 2·z_t·S1 + n·z_t² (moments of z − z_t), then
    μ̂ = S1'/(κ0 + n) and σ̂² = max(0, (κ0·σ0² + S2')/(κ0 + n) − μ̂²).
    An empty cell (all zero) reads exactly (0, σ0, 0, 0, 0).

    Args:
        stats: Cell statistics, shape (N, 5, ...), float.
        foot_z: Foot level z_t [m], shape (N,).

    Returns:
        Exposed channels, shape (N, 5, ...), float64.
    """
    k0, s0 = C.BELIEF_PRIOR_WEIGHT, C.BELIEF_PRIOR_SIGMA
    stats = np.asarray(stats, np.float64)
    zt = np.asarray(foot_z, np.float64).reshape((-1,) + (1,) * (stats.ndim - 2))
    n, s1, s2 = stats[:, N], stats[:, S1], stats[:, S2]
    s1_rel = s1 - n * zt
    s2_rel = s2 - 2.0 * zt * s1 + n * zt * zt
    mu_hat = s1_rel / (k0 + n)
    var = np.maximum(0.0, (k0 * s0 * s0 + s2_rel) / (k0 + n) - mu_hat * mu_hat)
    return np.stack([mu_hat, np.sqrt(var), n, stats[:, G], stats[:, V]], axis=1)


def view(state: BeliefState, agent_xy: np.ndarray, yaw: np.ndarray, foot_z: np.ndarray) -> np.ndarray:
    """The yaw-aligned V × V view of every environment's grid (§8).

    Each view cell reads the stored cell containing its centre (:func:`view_cell_centres`):
    ``floor(centre / r) − origin`` — the nearest stored cell centre, ties rounded up
    (floor(u + 0.5) on cell-centre coordinates u = centre/r − 1/2; never half-to-even).
    A view cell whose centre falls outside the stored grid (possible only when ``agent_xy`` is
    not where the grid was last centred) reads as an empty cell.

    Args:
        state: Belief state of N environments (read only).
        agent_xy: Agent body-centre positions [m], shape (N, 2), float32.
        yaw: Body yaw ψ [rad], shape (N,), float32.
        foot_z: Foot level z_t [m], shape (N,), float32.

    Returns:
        View, shape (N, 5, V, V), float32, indexed ``[n, channel, i, j]``; channels μ̂ [m], σ̂ [m],
        n_c, n_g, n_v (raw decayed counts).
    """
    scale = state.scale
    nenv, v, L = state.num_envs, scale.view, scale.grid
    centres = view_cell_centres(agent_xy, yaw, scale)  # (N, V, V, 2)
    cell = world_cell(centres, scale.resolution) - np.asarray(state.origin, np.int64)[:, None, None, :]
    inside = ((cell >= 0) & (cell < L)).all(axis=-1)  # (N, V, V)
    ix = np.where(inside, cell[..., 0], 0)
    iy = np.where(inside, cell[..., 1], 0)
    env = np.arange(nenv)[:, None, None]
    sampled = np.asarray(state.stats, np.float64)[env, :, iy, ix]  # (N, V, V, 5)
    sampled = np.where(inside[..., None], sampled, 0.0)
    sampled = np.moveaxis(sampled, -1, 1)  # (N, 5, V, V)
    return exposure(sampled, foot_z).astype(np.float32).reshape(nenv, 5, v, v)
