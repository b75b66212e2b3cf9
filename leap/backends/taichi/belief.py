"""Belief maps in Taichi (§8): reset, one control-step update, and the yaw-aligned view.

Same numbers as the reference (``leap/backends/numpy/belief.py``): stored cell ``[iy, ix]`` of
environment n is world cell ``origin[n] + (ix, iy)``, a point p lies in world cell
``floor(p / r)`` (computed in float64, like the reference), and the grid is kept centred with
``origin = floor(agent_xy / r) − L // 2``.

An update is one kernel launch over all environments, with three stages that Taichi runs in
order (top-level loops of one kernel):

1. per (n, channel, cell): scroll (read the old grid at the cell shifted by
   new_origin − origin, zero where scrolled in), decay by α, and one diffusion step
   X ← X + λ·Δ₄X on n, S1, S2 with a zero-flux boundary (a missing neighbour counts as the cell
   itself) — written, in float64, to a work grid;
2. the new origins;
3. scatter into the work grid: terrain points (n += 1, S1 += z, S2 += z²), goal hits (G += 1),
   the agent's visit (V += 1); non-finite and out-of-grid points are dropped; then the work grid
   is rounded to float32 into the state, once, as the reference does. On the CPU one thread adds
   one environment's points in order (no atomics; the reference's summation order, so the state
   is bit-identical); on CUDA one thread per point adds with float64 atomics (order-dependent
   only in the last float64 bits, below float32 rounding).

Grids are walked one row per thread (the row serially), which keeps the index arithmetic out of
the inner loop; the float64 work grid is kept between updates (``_work_grid``).

The view reads, per (n, i, j), the stored cell containing the view cell's centre
agent_xy + R(ψ)·((i − (V−1)/2)·r, (j − (V−1)/2)·r) and exposes (μ̂, σ̂, n_c, n_g, n_v) relative to
foot level (the reference's cancellation-free form: an empty cell reads exactly (0, σ0, 0, 0, 0)),
all in float64 and rounded once. Constants (α, λ, κ0, σ0, r, L, V) are kernel arguments.
"""

# No `from __future__ import annotations` here: Taichi reads kernel annotations as objects.
import threading
from typing import Any

from leap import constants as C
from leap.api import BeliefState
from leap.backends.taichi import runtime as rt
from leap.backends.taichi.runtime import ti

__all__ = ["reset", "update", "view"]


@ti.func
def _world_cell(x: ti.f32, res: ti.f64) -> ti.f64:
    """floor(x / r) in float64 (an exact integer value)."""
    return ti.floor(ti.cast(x, ti.f64) / res)


@ti.kernel
def _reset(
    stats: ti.types.ndarray(dtype=ti.f32, ndim=4),
    origin: ti.types.ndarray(dtype=ti.i32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=1),
    agent_xy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    res: ti.f64,
    half: ti.i32,
):
    for n, c, iy in ti.ndrange(stats.shape[0], stats.shape[1], stats.shape[2]):
        if mask[n] != 0:
            for ix in range(stats.shape[3]):
                stats[n, c, iy, ix] = 0.0
    for n in range(stats.shape[0]):
        if mask[n] != 0:
            for a in ti.static(range(2)):
                origin[n, a] = ti.cast(_world_cell(agent_xy[n, a], res), ti.i32) - half


@ti.func
def _scrolled(
    stats: ti.template(), n: ti.i32, c: ti.i32, jy: ti.i32, jx: ti.i32, sy: ti.i32, sx: ti.i32, decay: ti.f64
) -> ti.f64:
    """Decayed old value landing in stored cell (jy, jx) after a scroll by (sx, sy); 0 if scrolled in."""
    L = stats.shape[3]
    v = ti.cast(0.0, ti.f64)
    ky = jy + sy
    kx = jx + sx
    if 0 <= ky < L and 0 <= kx < L:
        v = ti.cast(stats[n, c, ky, kx], ti.f64)
    return v * decay


@ti.kernel
def _advance(
    stats: ti.types.ndarray(dtype=ti.f32, ndim=4),
    origin: ti.types.ndarray(dtype=ti.i32, ndim=2),
    agent_xy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    work: ti.types.ndarray(dtype=ti.f64, ndim=4),
    shift: ti.types.ndarray(dtype=ti.i32, ndim=2),
    res: ti.f64,
    half: ti.i32,
    decay: ti.f64,
    diffusion: ti.f64,
):
    L = stats.shape[3]
    # Scroll by new_origin − origin, new_origin = floor(agent_xy / r) − L // 2 (once per environment).
    for n in range(stats.shape[0]):
        for a in ti.static(range(2)):
            shift[n, a] = ti.cast(_world_cell(agent_xy[n, a], res), ti.i32) - half - origin[n, a]
    # One thread per grid row (n, c, iy); the row is walked serially (cheap index arithmetic).
    for n, c, iy in ti.ndrange(stats.shape[0], stats.shape[1], L):
        sx = shift[n, 0]
        sy = shift[n, 1]
        for ix in range(L):
            # 1. scroll so the agent's cell becomes stored cell L // 2, 2. decay (§8).
            x = _scrolled(stats, n, c, iy, ix, sy, sx, decay)
            if c <= 2:
                # 3. X ← X + λ·Δ₄X on n, S1, S2; a neighbour outside the grid is the cell itself.
                up = x
                down = x
                left = x
                right = x
                if iy > 0:
                    up = _scrolled(stats, n, c, iy - 1, ix, sy, sx, decay)
                if iy < L - 1:
                    down = _scrolled(stats, n, c, iy + 1, ix, sy, sx, decay)
                if ix > 0:
                    left = _scrolled(stats, n, c, iy, ix - 1, sy, sx, decay)
                if ix < L - 1:
                    right = _scrolled(stats, n, c, iy, ix + 1, sy, sx, decay)
                x = x + diffusion * (up + down + left + right - 4.0 * x)
            work[n, c, iy, ix] = x
    for n in range(stats.shape[0]):
        for a in ti.static(range(2)):
            origin[n, a] += shift[n, a]


@ti.func
def _stored_cell(px: ti.f32, py: ti.f32, ox: ti.i32, oy: ti.i32, res: ti.f64, L: ti.i32) -> ti.math.ivec2:
    """Stored cell (ix, iy) containing (px, py): floor(p / r) − origin; (−1, −1) if outside or non-finite."""
    cell = ti.math.ivec2(-1, -1)
    if ti.abs(px) < ti.math.inf and ti.abs(py) < ti.math.inf:
        cx = _world_cell(px, res) - ti.cast(ox, ti.f64)
        cy = _world_cell(py, res) - ti.cast(oy, ti.f64)
        if 0.0 <= cx < ti.cast(L, ti.f64) and 0.0 <= cy < ti.cast(L, ti.f64):
            cell = ti.math.ivec2(ti.cast(cx, ti.i32), ti.cast(cy, ti.i32))
    return cell


@ti.func
def _add_point(
    work: ti.template(),
    points: ti.template(),
    point_mask: ti.template(),
    origin: ti.template(),
    n: ti.i32,
    p: ti.i32,
    res: ti.f64,
    L: ti.i32,
):
    """4. n += 1, S1 += z, S2 += z² in the stored cell of terrain point p (z in float64)."""
    if point_mask[n, p] != 0 and ti.abs(points[n, p, 2]) < ti.math.inf:
        cell = _stored_cell(points[n, p, 0], points[n, p, 1], origin[n, 0], origin[n, 1], res, L)
        if cell[0] >= 0:
            z = ti.cast(points[n, p, 2], ti.f64)
            ti.atomic_add(work[n, 0, cell[1], cell[0]], 1.0)
            ti.atomic_add(work[n, 1, cell[1], cell[0]], z)
            ti.atomic_add(work[n, 2, cell[1], cell[0]], z * z)


@ti.func
def _add_goal(
    work: ti.template(),
    goal_points: ti.template(),
    goal_mask: ti.template(),
    origin: ti.template(),
    n: ti.i32,
    q: ti.i32,
    res: ti.f64,
    L: ti.i32,
):
    """5. G += 1 in the stored cell of goal hit q."""
    if goal_mask[n, q] != 0:
        cell = _stored_cell(goal_points[n, q, 0], goal_points[n, q, 1], origin[n, 0], origin[n, 1], res, L)
        if cell[0] >= 0:
            ti.atomic_add(work[n, 3, cell[1], cell[0]], 1.0)


@ti.kernel
def _scatter(
    stats: ti.types.ndarray(dtype=ti.f32, ndim=4),
    origin: ti.types.ndarray(dtype=ti.i32, ndim=2),
    agent_xy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    work: ti.types.ndarray(dtype=ti.f64, ndim=4),
    points: ti.types.ndarray(dtype=ti.f32, ndim=3),
    point_mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    goal_points: ti.types.ndarray(dtype=ti.f32, ndim=3),
    goal_mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    res: ti.f64,
    per_env: ti.template(),
):
    N = stats.shape[0]
    L = stats.shape[3]
    # 4. terrain points: n += 1, S1 += z, S2 += z² (z in float64, as the reference).
    if ti.static(per_env):
        # CPU: one thread per environment adds its points in order (no atomics; deterministic and
        # the same summation order as the reference's np.add.at).
        for n in range(N):
            for p in range(points.shape[1]):
                _add_point(work, points, point_mask, origin, n, p, res, L)
            for q in range(goal_points.shape[1]):
                _add_goal(work, goal_points, goal_mask, origin, n, q, res, L)
    else:
        # GPU: one thread per point, float64 atomics.
        for n, p in ti.ndrange(N, points.shape[1]):
            _add_point(work, points, point_mask, origin, n, p, res, L)
        # 5. goal hits: G += 1.
        for n, q in ti.ndrange(N, goal_points.shape[1]):
            _add_goal(work, goal_points, goal_mask, origin, n, q, res, L)
    # 6. the agent's visit: V += 1 (stored cell L // 2 by construction of the scroll).
    for n in range(N):
        cell = _stored_cell(agent_xy[n, 0], agent_xy[n, 1], origin[n, 0], origin[n, 1], res, L)
        if cell[0] >= 0:
            work[n, 4, cell[1], cell[0]] += 1.0
    for n, c, iy in ti.ndrange(N, stats.shape[1], L):
        for ix in range(L):
            stats[n, c, iy, ix] = ti.cast(work[n, c, iy, ix], ti.f32)


@ti.kernel
def _view(
    stats: ti.types.ndarray(dtype=ti.f32, ndim=4),
    origin: ti.types.ndarray(dtype=ti.i32, ndim=2),
    agent_xy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    yaw: ti.types.ndarray(dtype=ti.f32, ndim=1),
    foot_z: ti.types.ndarray(dtype=ti.f32, ndim=1),
    out: ti.types.ndarray(dtype=ti.f32, ndim=4),
    res: ti.f64,
    prior_weight: ti.f64,
    prior_sigma: ti.f64,
):
    L = stats.shape[3]
    V = out.shape[2]
    centre = (ti.cast(V, ti.f64) - 1.0) / 2.0
    for n, i, j in ti.ndrange(out.shape[0], V, V):
        psi = ti.cast(yaw[n], ti.f64)
        c = ti.cos(psi)
        s = ti.sin(psi)
        a = (ti.cast(i, ti.f64) - centre) * res  # along the heading
        b = (ti.cast(j, ti.f64) - centre) * res  # to the left
        x = ti.cast(agent_xy[n, 0], ti.f64) + c * a - s * b
        y = ti.cast(agent_xy[n, 1], ti.f64) + s * a + c * b
        cx = ti.floor(x / res) - ti.cast(origin[n, 0], ti.f64)
        cy = ti.floor(y / res) - ti.cast(origin[n, 1], ti.f64)
        cnt = ti.cast(0.0, ti.f64)
        s1 = ti.cast(0.0, ti.f64)
        s2 = ti.cast(0.0, ti.f64)
        g = ti.cast(0.0, ti.f64)
        v = ti.cast(0.0, ti.f64)
        if 0.0 <= cx < ti.cast(L, ti.f64) and 0.0 <= cy < ti.cast(L, ti.f64):
            kx = ti.cast(cx, ti.i32)
            ky = ti.cast(cy, ti.i32)
            cnt = ti.cast(stats[n, 0, ky, kx], ti.f64)
            s1 = ti.cast(stats[n, 1, ky, kx], ti.f64)
            s2 = ti.cast(stats[n, 2, ky, kx], ti.f64)
            g = ti.cast(stats[n, 3, ky, kx], ti.f64)
            v = ti.cast(stats[n, 4, ky, kx], ti.f64)
        # Exposure relative to foot level z_t (§8): moments of z − z_t.
        zt = ti.cast(foot_z[n], ti.f64)
        s1_rel = s1 - cnt * zt
        s2_rel = s2 - 2.0 * zt * s1 + cnt * zt * zt
        mu_hat = s1_rel / (prior_weight + cnt)
        var = ti.max(
            0.0, (prior_weight * prior_sigma * prior_sigma + s2_rel) / (prior_weight + cnt) - mu_hat * mu_hat
        )
        out[n, 0, i, j] = ti.cast(mu_hat, ti.f32)
        out[n, 1, i, j] = ti.cast(ti.sqrt(var), ti.f32)
        out[n, 2, i, j] = ti.cast(cnt, ti.f32)
        out[n, 3, i, j] = ti.cast(g, ti.f32)
        out[n, 4, i, j] = ti.cast(v, ti.f32)


_work = threading.local()


def _work_grid(stats: Any) -> tuple[Any, Any]:
    """The float64 work grid and (N, 2) int32 shifts for ``stats``, reused across updates.

    One set per thread, kept for the last (kind, device, shape) seen.

    Allocating (and first touching) ~100 MB per update at 1024 environments costs more than the
    update itself on the CPU, so the buffer is kept; its contents never outlive one update.
    """
    key = (rt.is_torch(stats), str(getattr(stats, "device", "cpu")), tuple(int(s) for s in stats.shape))
    cache = getattr(_work, "grids", None)
    if cache is None or cache[0] != key:
        cache = (key, rt.empty(stats, key[2], "float64"), rt.empty(stats, (key[2][0], 2), "int32"))
        _work.grids = cache
    return cache[1], cache[2]


def _check_writable(state: BeliefState) -> None:
    if not (rt.is_contiguous(state.stats) and rt.is_contiguous(state.origin)):
        raise ValueError(
            "state.stats and state.origin must be C-contiguous for the taichi backend "
            "(it updates them in place)"
        )


def reset(state: BeliefState, mask: Any, agent_xy: Any) -> None:
    """Empty the masked environments' grids and centre them on their agents (in place).

    Args:
        state: Belief state, ``stats`` (N, 5, L, L) float32, ``origin`` (N, 2) int32.
        mask: Environments to reset, shape (N,), bool.
        agent_xy: Agent positions [m], shape (N, 2), float32.
    """
    rt.ensure_arch(state.stats, mask, agent_xy)
    _check_writable(state)
    if state.num_envs:
        _reset(
            state.stats,
            state.origin,
            rt.as_u8(mask),
            rt.contiguous(agent_xy),
            float(state.scale.resolution),
            state.scale.grid // 2,
        )


def update(
    state: BeliefState, agent_xy: Any, points: Any, point_mask: Any, goal_points: Any, goal_mask: Any
) -> None:
    """One control step of every environment's grid, in place, in the order of §8.

    Args:
        state: Belief state (modified in place).
        agent_xy: Agent positions [m], shape (N, 2), float32.
        points: Terrain hit points [m], shape (N, P, 3), float32.
        point_mask: Real hits, shape (N, P), bool.
        goal_points: Goal-ray hits on the sphere [m], shape (N, Q, 3), float32.
        goal_mask: Real goal hits, shape (N, Q), bool.
    """
    rt.ensure_arch(state.stats, agent_xy, points)
    _check_writable(state)
    scale = state.scale
    if not state.num_envs:
        return
    agent_xy = rt.contiguous(agent_xy)
    work, shift = _work_grid(state.stats)
    _advance(
        state.stats,
        state.origin,
        agent_xy,
        work,
        shift,
        float(scale.resolution),
        scale.grid // 2,
        float(scale.decay),
        float(scale.diffusion),
    )
    _scatter(
        state.stats,
        state.origin,
        agent_xy,
        work,
        rt.contiguous(points),
        rt.as_u8(point_mask),
        rt.contiguous(goal_points),
        rt.as_u8(goal_mask),
        float(scale.resolution),
        rt.current_arch() == "cpu",
    )


def view(state: BeliefState, agent_xy: Any, yaw: Any, foot_z: Any, out: Any | None) -> Any:
    """The yaw-aligned V × V view with channels (μ̂, σ̂, n_c, n_g, n_v) (§8).

    Args:
        state: Belief state (read only).
        agent_xy: Agent positions [m], shape (N, 2), float32.
        yaw: Body yaw ψ [rad], shape (N,), float32.
        foot_z: Foot level z_t [m], shape (N,), float32.
        out: Optional preallocated output, shape (N, 5, V, V), float32.

    Returns:
        The view, shape (N, 5, V, V), float32, of the state's kind/device (``out`` when given).
    """
    rt.ensure_arch(state.stats, agent_xy, yaw)
    v = state.scale.view
    shape = (state.num_envs, 5, v, v)
    target = out if out is not None and rt.is_contiguous(out) else rt.empty(state.stats, shape, "float32")
    if state.num_envs:
        _view(
            rt.contiguous(state.stats),
            rt.contiguous(state.origin),
            rt.contiguous(agent_xy),
            rt.contiguous(yaw),
            rt.contiguous(foot_z),
            target,
            float(state.scale.resolution),
            float(C.BELIEF_PRIOR_WEIGHT),
            float(C.BELIEF_PRIOR_SIGMA),
        )
    if out is not None and target is not out:
        rt.copy_into(out, target)
        return out
    return target
