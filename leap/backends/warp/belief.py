"""Warp belief maps: reset, the six-step update and the yaw-aligned view, batched over envs (§8).

Same function as the NumPy reference (``leap/backends/numpy/belief.py``); read its docstring for
the storage layout (``stats[n, c, iy, ix]``, channels (n, S1, S2, G, V); stored cell [iy, ix] is
world cell ``origin + (ix, iy)``; the agent's world cell sits in stored cell L // 2).

Cell lookups (``floor(xy / r)``, the view's rotated sample points) are computed in float64 so
that a point lands in the same cell as in the reference; the statistics are float32 in the state
and the exposure (μ̂, σ̂) is evaluated in float64 relative to foot level, so an unobserved cell
reads exactly (0, σ0, 0, 0, 0). One update is four launches:

1. ``_scroll_decay_diffuse`` (N, 5, L, L) reads a copy of the old grids and writes the new ones:
   scroll + decay + one zero-flux diffusion step fused (decay and diffusion are linear, so
   α·(X + λΔ₄X) of the scrolled grid equals the reference's diffuse-after-decay);
2. ``_scatter_points`` (N, P): n += 1, S1 += z, S2 += z² with ``wp.atomic_add``;
3. ``_scatter_goals`` (N, Q): G += 1 with ``wp.atomic_add``;
4. ``_finish`` (N): V += 1 in the centre cell and the new origin stored.

Atomic sums add in an unspecified order; the result equals the reference's up to float32 rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from leap import constants as C
from leap._arrays import is_torch
from leap.api import BeliefState
from leap.backends.warp import runtime as rt

# Forward kernels only: no adjoints are generated or compiled (halves compile time and code size).
wp.set_module_options({"enable_backward": False})

__all__ = ["reset", "update", "view"]


def _contiguous(x: Any) -> Any:
    return x.contiguous() if is_torch(x) else np.ascontiguousarray(x)


@wp.func
def _world_cell(x: float, resolution: wp.float64) -> int:
    """floor(x / r) in float64: the world cell containing coordinate x [m]."""
    return int(wp.floor(wp.float64(x) / resolution))


@wp.kernel
def _reset_kernel(
    mask: wp.array(dtype=wp.uint8),
    agent_xy: wp.array2d(dtype=wp.float32),
    resolution: wp.float64,
    half: int,
    stats: wp.array4d(dtype=wp.float32),
    origin: wp.array2d(dtype=wp.int32),
):
    """Zero the grid of every masked env and centre it: origin = floor(agent_xy / r) − L // 2."""
    n, c, iy, ix = wp.tid()
    if mask[n] == wp.uint8(0):
        return
    stats[n, c, iy, ix] = 0.0
    if c == 0 and iy == 0 and ix == 0:
        origin[n, 0] = _world_cell(agent_xy[n, 0], resolution) - half
        origin[n, 1] = _world_cell(agent_xy[n, 1], resolution) - half


def reset(state: BeliefState, mask: Any, agent_xy: Any) -> None:
    """Clear the masked environments' grids and centre them on the agents (in place)."""
    device = rt.device_of(state.stats)
    n, L = state.num_envs, state.scale.grid
    with rt.stream_scope(state.stats):
        rt.launch(
            _reset_kernel,
            (n, 5, L, L),
            [
                rt.wrap(_contiguous(mask), wp.uint8, device),
                rt.wrap(_contiguous(agent_xy), wp.float32, device),
                wp.float64(state.scale.resolution),
                L // 2,
                rt.wrap(state.stats, wp.float32, device),
                rt.wrap(state.origin, wp.int32, device),
            ],
            device,
        )


@wp.func
def _shifted(old: wp.array4d(dtype=wp.float32), n: int, c: int, iy: int, ix: int, sx: int, sy: int) -> float:
    """Scrolled grid: new cell [iy, ix] is old cell [iy + sy, ix + sx]; 0 where there is none."""
    L = old.shape[2]
    jy = iy + sy
    jx = ix + sx
    if jy < 0 or jy >= L or jx < 0 or jx >= L:
        return 0.0
    return old[n, c, jy, jx]


@wp.kernel
def _scroll_decay_diffuse(
    old: wp.array4d(dtype=wp.float32),
    origin: wp.array2d(dtype=wp.int32),
    agent_xy: wp.array2d(dtype=wp.float32),
    resolution: wp.float64,
    half: int,
    decay: float,
    diffusion: float,
    stats: wp.array4d(dtype=wp.float32),
):
    """stats = α·(X + λ·Δ₄X) on n, S1, S2 and α·X on G, V, X the grid scrolled to the new origin."""
    n, c, iy, ix = wp.tid()
    L = old.shape[2]
    # 1. scroll: shift = new origin − old origin (cells scrolled in read 0).
    sx = _world_cell(agent_xy[n, 0], resolution) - half - origin[n, 0]
    sy = _world_cell(agent_xy[n, 1], resolution) - half - origin[n, 1]
    x = _shifted(old, n, c, iy, ix, sx, sy)
    if c <= 2:
        # 3. X + λ·Δ₄X, zero flux: a neighbour outside the grid contributes nothing.
        lap = float(0.0)  # noqa: UP018 (a mutable Warp variable, not a constant)
        if iy > 0:
            lap += _shifted(old, n, c, iy - 1, ix, sx, sy) - x
        if iy < L - 1:
            lap += _shifted(old, n, c, iy + 1, ix, sx, sy) - x
        if ix > 0:
            lap += _shifted(old, n, c, iy, ix - 1, sx, sy) - x
        if ix < L - 1:
            lap += _shifted(old, n, c, iy, ix + 1, sx, sy) - x
        x = x + diffusion * lap
    # 2. decay (applied after the linear diffusion: α·(X + λΔX) = αX + λΔ(αX)).
    stats[n, c, iy, ix] = decay * x


@wp.func
def _stored_cell(x: float, y: float, ox: int, oy: int, resolution: wp.float64, L: int) -> wp.vec2i:
    """Stored cell (ix, iy) containing world point (x, y), or (−1, −1) when outside / not finite."""
    if not (wp.isfinite(x) and wp.isfinite(y)):
        return wp.vec2i(-1, -1)
    ix = _world_cell(x, resolution) - ox
    iy = _world_cell(y, resolution) - oy
    if ix < 0 or ix >= L or iy < 0 or iy >= L:
        return wp.vec2i(-1, -1)
    return wp.vec2i(ix, iy)


@wp.kernel
def _scatter_points(
    points: wp.array3d(dtype=wp.float32),
    mask: wp.array2d(dtype=wp.uint8),
    agent_xy: wp.array2d(dtype=wp.float32),
    resolution: wp.float64,
    half: int,
    stats: wp.array4d(dtype=wp.float32),
):
    """4. n += 1, S1 += z, S2 += z² in the stored cell of each real terrain point."""
    n, p = wp.tid()
    if mask[n, p] == wp.uint8(0):
        return
    L = stats.shape[2]
    ox = _world_cell(agent_xy[n, 0], resolution) - half
    oy = _world_cell(agent_xy[n, 1], resolution) - half
    z = points[n, p, 2]
    cell = _stored_cell(points[n, p, 0], points[n, p, 1], ox, oy, resolution, L)
    if cell[0] < 0 or not wp.isfinite(z):
        return
    wp.atomic_add(stats, n, 0, cell[1], cell[0], 1.0)
    wp.atomic_add(stats, n, 1, cell[1], cell[0], z)
    wp.atomic_add(stats, n, 2, cell[1], cell[0], z * z)


@wp.kernel
def _scatter_goals(
    goal_points: wp.array3d(dtype=wp.float32),
    mask: wp.array2d(dtype=wp.uint8),
    agent_xy: wp.array2d(dtype=wp.float32),
    resolution: wp.float64,
    half: int,
    stats: wp.array4d(dtype=wp.float32),
):
    """5. G += 1 in the stored cell of each real goal-ray hit."""
    n, q = wp.tid()
    if mask[n, q] == wp.uint8(0):
        return
    L = stats.shape[2]
    ox = _world_cell(agent_xy[n, 0], resolution) - half
    oy = _world_cell(agent_xy[n, 1], resolution) - half
    cell = _stored_cell(goal_points[n, q, 0], goal_points[n, q, 1], ox, oy, resolution, L)
    if cell[0] < 0:
        return
    wp.atomic_add(stats, n, 3, cell[1], cell[0], 1.0)


@wp.kernel
def _finish(
    agent_xy: wp.array2d(dtype=wp.float32),
    resolution: wp.float64,
    half: int,
    stats: wp.array4d(dtype=wp.float32),
    origin: wp.array2d(dtype=wp.int32),
):
    """6. V += 1 in the agent's cell (the centre cell L // 2), and store the new origin."""
    n = wp.tid()
    stats[n, 4, half, half] = stats[n, 4, half, half] + 1.0
    origin[n, 0] = _world_cell(agent_xy[n, 0], resolution) - half
    origin[n, 1] = _world_cell(agent_xy[n, 1], resolution) - half


def update(
    state: BeliefState, agent_xy: Any, points: Any, point_mask: Any, goal_points: Any, goal_mask: Any
) -> None:
    """One control step of every environment's grids, in place, in the order of §8.

    Arguments are assumed valid (``leap.api.Backend.belief_update`` checks them); shapes:
    agent_xy (N, 2) [m], points (N, P, 3) [m], point_mask (N, P), goal_points (N, Q, 3) [m],
    goal_mask (N, Q), all on the state's device.
    """
    scale = state.scale
    device = rt.device_of(state.stats)
    n, L = state.num_envs, scale.grid
    if n == 0:
        return
    res, half = wp.float64(scale.resolution), L // 2
    with rt.stream_scope(state.stats):
        stats = rt.wrap(state.stats, wp.float32, device)
        origin = rt.wrap(state.origin, wp.int32, device)
        xy = rt.wrap(_contiguous(agent_xy), wp.float32, device)
        # The old grids, read by the fused kernel while it writes the new ones (allocated like the
        # state, so torch's caching allocator / graph pool serves CUDA tensors).
        old = rt.wrap(
            rt.empty_like_kind(state.stats, tuple(state.stats.shape), np.float32), wp.float32, device
        )
        wp.copy(old, stats)
        rt.launch(
            _scroll_decay_diffuse,
            (n, 5, L, L),
            [old, origin, xy, res, half, float(scale.decay), float(scale.diffusion), stats],
            device,
        )
        rt.launch(
            _scatter_points,
            (n, int(points.shape[1])),
            [
                rt.wrap(_contiguous(points), wp.float32, device),
                rt.wrap(_contiguous(point_mask), wp.uint8, device),
                xy,
                res,
                half,
                stats,
            ],
            device,
        )
        rt.launch(
            _scatter_goals,
            (n, int(goal_points.shape[1])),
            [
                rt.wrap(_contiguous(goal_points), wp.float32, device),
                rt.wrap(_contiguous(goal_mask), wp.uint8, device),
                xy,
                res,
                half,
                stats,
            ],
            device,
        )
        rt.launch(_finish, n, [xy, res, half, stats, origin], device)


@wp.kernel
def _view_kernel(
    stats: wp.array4d(dtype=wp.float32),
    origin: wp.array2d(dtype=wp.int32),
    agent_xy: wp.array2d(dtype=wp.float32),
    yaw: wp.array(dtype=wp.float32),
    foot_z: wp.array(dtype=wp.float32),
    resolution: wp.float64,
    prior_weight: wp.float64,
    prior_sigma: wp.float64,
    out: wp.array4d(dtype=wp.float32),
):
    """View cell (i, j) of env n: sample its stored cell and expose (μ̂, σ̂, n, G, V)."""
    n, i, j = wp.tid()
    L = stats.shape[2]
    v = out.shape[2]
    # Centre at body-yaw offset (a, b) = ((i − (V−1)/2)·r, (j − (V−1)/2)·r), rotated by ψ.
    centre = wp.float64(v - 1) * wp.float64(0.5)
    a = (wp.float64(i) - centre) * resolution
    b = (wp.float64(j) - centre) * resolution
    psi = wp.float64(yaw[n])
    cs = wp.cos(psi)
    sn = wp.sin(psi)
    x = wp.float64(agent_xy[n, 0]) + cs * a - sn * b
    y = wp.float64(agent_xy[n, 1]) + sn * a + cs * b
    ix = int(wp.floor(x / resolution)) - origin[n, 0]
    iy = int(wp.floor(y / resolution)) - origin[n, 1]
    cnt = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    g = float(0.0)  # noqa: UP018 (a mutable Warp variable, not a constant)
    vis = float(0.0)  # noqa: UP018 (a mutable Warp variable, not a constant)
    if ix >= 0 and ix < L and iy >= 0 and iy < L:  # outside the grid reads as an empty cell
        cnt = wp.float64(stats[n, 0, iy, ix])
        s1 = wp.float64(stats[n, 1, iy, ix])
        s2 = wp.float64(stats[n, 2, iy, ix])
        g = stats[n, 3, iy, ix]
        vis = stats[n, 4, iy, ix]
    # Moments of z − z_t (less cancellation): S1' = S1 − n·z_t, S2' = S2 − 2·z_t·S1 + n·z_t²;
    # μ̂ = S1'/(κ0 + n), σ̂² = max(0, (κ0·σ0² + S2')/(κ0 + n) − μ̂²).
    zt = wp.float64(foot_z[n])
    s1r = s1 - cnt * zt
    s2r = s2 - wp.float64(2.0) * zt * s1 + cnt * zt * zt
    m = prior_weight + cnt
    mu_hat = s1r / m
    var = wp.max(wp.float64(0.0), (prior_weight * prior_sigma * prior_sigma + s2r) / m - mu_hat * mu_hat)
    out[n, 0, i, j] = wp.float32(mu_hat)
    out[n, 1, i, j] = wp.float32(wp.sqrt(var))
    out[n, 2, i, j] = wp.float32(cnt)
    out[n, 3, i, j] = g
    out[n, 4, i, j] = vis


def view(state: BeliefState, agent_xy: Any, yaw: Any, foot_z: Any, out: Any | None = None) -> Any:
    """The yaw-aligned V × V view (μ̂, σ̂, n_c, n_g, n_v) of every environment (§8).

    Returns:
        View, shape (N, 5, V, V), float32, ``[n, channel, i, j]``, same kind and device as the
        state (``out`` when given).
    """
    scale = state.scale
    device = rt.device_of(state.stats)
    n, v = state.num_envs, scale.view
    if out is None:
        out = rt.empty_like_kind(state.stats, (n, 5, v, v), np.float32)
    with rt.stream_scope(state.stats):
        rt.launch(
            _view_kernel,
            (n, v, v),
            [
                rt.wrap(state.stats, wp.float32, device),
                rt.wrap(state.origin, wp.int32, device),
                rt.wrap(_contiguous(agent_xy), wp.float32, device),
                rt.wrap(_contiguous(yaw), wp.float32, device),
                rt.wrap(_contiguous(foot_z), wp.float32, device),
                wp.float64(scale.resolution),
                wp.float64(C.BELIEF_PRIOR_WEIGHT),
                wp.float64(C.BELIEF_PRIOR_SIGMA),
                rt.wrap(out, wp.float32, device),
            ],
            device,
        )
    return out
