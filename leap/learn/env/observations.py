"""Observation terms (§9): robot state (33), privileged vector (110) and GT maps (2 × 32 × 32).

Small pure functions on (N, ...) tensors. Layouts (index ranges are Python slices):

Robot state (33), ``ROBOT_STATE_LAYOUT``:
    [6(k−1) : 6k] for k = 1..4: a_{t−k} (raw action, 4), then v_{t−k+1}, ψ̇_{t−k+1} (the speed
    [m/s] and yaw rate [rad/s] that action produced) — k = 1 (most recent) first;
    [24:27] camera optical axis in the body frame (unit); [27:29] actual pan/tilt rates [rad/s];
    [29] body height z_t [m] (world z of the body centre = terrain height of its cell);
    [30:33] gravity direction in the body frame (unit, (0, 0, −1) on flat ground).

Privileged vector (110), ``PRIVILEGED_LAYOUT``:
    [0:5] family one-hot (``FAMILIES`` order); [5:105] instance one-hot (seed 0..99; all zero for a
    held-out seed); [105] difficulty d_i; [106] clip(φ(x_t)/φ(x0*), 0, clip) (+inf φ → clip);
    [107:110] goal-marker centre in the yaw-aligned body frame (x along heading, y left, z up,
    relative to the body centre (x_t, y_t, z_t)) [m].
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import torch

from leap import constants as C
from leap.api import Backend, BeliefState
from leap.learn.env._device import constant, plain_tensors
from leap.learn.env.tiles import TilePool

__all__ = [
    "HISTORY",
    "PRIVILEGED_LAYOUT",
    "ROBOT_STATE_LAYOUT",
    "belief_view",
    "gt_maps",
    "gt_maps_scales",
    "privileged_vector",
    "robot_state",
    "view_points",
    "yaw_frame",
]

HISTORY = 4
"""Steps of (raw action, produced v, ψ̇) in the robot state (§9)."""

ROBOT_STATE_LAYOUT: dict[str, slice] = {
    **{f"history_{k}": slice(6 * (k - 1), 6 * k) for k in range(1, HISTORY + 1)},
    "camera_direction": slice(24, 27),
    "gimbal_rates": slice(27, 29),
    "height": slice(29, 30),
    "gravity": slice(30, 33),
}
PRIVILEGED_LAYOUT: dict[str, slice] = {
    "family": slice(0, 5),
    "instance": slice(5, 105),
    "difficulty": slice(105, 106),
    "phi_ratio": slice(106, 107),
    "goal": slice(107, 110),
}
assert ROBOT_STATE_LAYOUT["gravity"].stop == C.ROBOT_STATE_DIM
assert PRIVILEGED_LAYOUT["goal"].stop == C.PRIVILEGED_DIM


def robot_state(
    history: torch.Tensor,
    camera_direction: torch.Tensor,
    gimbal_rates: torch.Tensor,
    height: torch.Tensor,
    gravity: torch.Tensor,
) -> torch.Tensor:
    """Concatenate the robot state (§9), shape (N, 33), float32.

    Args:
        history: (raw action, v, ψ̇) of the last 4 steps, most recent first, shape (N, 4, 6).
        camera_direction: Optical axis in the body frame, shape (N, 3).
        gimbal_rates: Actual (pan, tilt) rates [rad/s], shape (N, 2).
        height: Body height z_t [m], shape (N,).
        gravity: Unit gravity direction in the body frame, shape (N, 3).
    """
    n = history.shape[0]
    return torch.cat(
        [history.reshape(n, 6 * HISTORY), camera_direction, gimbal_rates, height[:, None], gravity], dim=1
    )


def yaw_frame(yaw: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """World xy vectors rotated into the yaw-aligned frame (x along heading, y left), shape (N, ..., 2)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    while c.dim() < vec.dim() - 1:
        c, s = c[..., None], s[..., None]
    return torch.stack([c * vec[..., 0] + s * vec[..., 1], -s * vec[..., 0] + c * vec[..., 1]], dim=-1)


def privileged_vector(
    *,
    family: torch.Tensor,
    instance: torch.Tensor,
    difficulty: torch.Tensor,
    phi: torch.Tensor,
    phi_star: torch.Tensor,
    goal_rel: torch.Tensor,
    phi_clip: float,
) -> torch.Tensor:
    """Privileged critic vector (§9), shape (N, 110), float32.

    Args:
        family: Family index, shape (N,), int64, in [0, 5).
        instance: Instance index, shape (N,), int64, in [0, 100) or −1 (no one-hot).
        difficulty: d_i, shape (N,).
        phi: φ(x_t) [m], shape (N,), may be +inf.
        phi_star: φ(x0*) [m], shape (N,), > 0.
        goal_rel: Goal-marker centre in the yaw-aligned body frame [m], shape (N, 3).
        phi_clip: Upper clip of φ(x_t)/φ(x0*); +inf φ reads this value.
    """
    # One-hots as comparisons with a cached arange: F.one_hot reads min/max back to the host
    # (2 syncs on CPU) and the scatter of the instance one-hot needed a boolean mask (a nonzero
    # sync); an instance of −1 matches no column, so held-out seeds stay all zero.
    dev = family.device
    fam = (family[:, None] == constant(tuple(range(len(C.FAMILIES))), dev, torch.int64)).float()
    inst = (instance[:, None] == constant(tuple(range(len(C.TRAIN_SEEDS))), dev, torch.int64)).float()
    ratio = torch.where(torch.isfinite(phi), phi / phi_star, phi_clip).clamp(0.0, phi_clip)
    return torch.cat([fam, inst, difficulty[:, None].float(), ratio[:, None], goal_rel], dim=1)


def belief_view(
    backend: Backend, state: BeliefState, xy: torch.Tensor, yaw: torch.Tensor, foot_z: torch.Tensor
) -> torch.Tensor:
    """The ``bm_fine`` / ``bm_coarse`` observation of one belief scale (§8, §9): the backend's
    yaw-aligned view (μ̂ [m], σ̂ [m], n_c, n_g, n_v), shape (N, 5, V, V), float32, on ``xy.device``.

    Torch in and out; a NumPy-only backend gets NumPy arrays (its state is NumPy) and its view is
    copied back to ``xy.device``. Used by ``NavEnv`` and ``leap.belief.BeliefMapper``.

    Args:
        backend: The backend that owns ``state``.
        state: Belief state of N environments (read only).
        xy: Body-centre position [m], shape (N, 2), float32.
        yaw: Heading ψ [rad], shape (N,), float32.
        foot_z: Foot level z_t [m], shape (N,), float32.
    """
    if backend.accepts_torch:
        return backend.belief_view(state, agent_xy=xy, yaw=yaw, foot_z=foot_z)
    view = backend.belief_view(
        state, agent_xy=xy.cpu().numpy(), yaw=yaw.cpu().numpy(), foot_z=foot_z.cpu().numpy()
    )
    return torch.from_numpy(np.asarray(view, np.float32)).to(xy.device)


def view_points(xy: torch.Tensor, yaw: torch.Tensor, resolution: float, size: int) -> torch.Tensor:
    """World xy of the yaw-aligned view-cell centres (§8), shape (N, size, size, 2).

    View cell (i, j) sits at body-yaw-frame offset ((i − (size−1)/2)·r, (j − (size−1)/2)·r),
    i along the heading, j to the left — the same grid as the belief view.
    """
    fi, fj = _view_offsets(size, resolution, xy.device, xy.dtype)  # forward, left offsets (size, size)
    return _rotate_offsets(xy, torch.cos(yaw)[:, None, None], torch.sin(yaw)[:, None, None], fi, fj)


def _rotate_offsets(
    xy: torch.Tensor, c: torch.Tensor, s: torch.Tensor, fi: torch.Tensor, fj: torch.Tensor
) -> torch.Tensor:
    """World xy (N, V, V, 2) of yaw-frame offsets (fi forward, fj left; (V, V)) around ``xy``;
    ``c``, ``s``: cos and sin of the yaw, (N, 1, 1)."""
    x = xy[:, 0, None, None] + c * fi - s * fj
    y = xy[:, 1, None, None] + s * fi + c * fj
    return torch.stack([x, y], dim=-1)


@functools.lru_cache(maxsize=16)
def _view_offsets(
    size: int, resolution: float, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """The (forward, left) offset grids of :func:`view_points`, each (size, size), made once per
    device (they are constants: 3 kernels per call saved). Shared: never write to them."""
    with plain_tensors():
        k = (torch.arange(size, dtype=dtype, device=device) - (size - 1) / 2) * resolution
        return torch.meshgrid(k, k, indexing="ij")


def gt_maps(
    pool: TilePool,
    tile: torch.Tensor,
    xy: torch.Tensor,
    yaw: torch.Tensor,
    foot_z: torch.Tensor,
    goal_xy: torch.Tensor,
    scale: C.BeliefScale,
    *,
    height_clip: float,
) -> torch.Tensor:
    """Ground-truth maps on the view grid of one scale (§9), shape (N, 2, V, V), float32.

    Channel 0: terrain height of the tile cell containing the view-cell centre, minus foot level
    z_t, clipped to ±``height_clip`` (off the tile: −``height_clip``). Channel 1: 1 where the view-cell
    centre lies within the goal marker's xy disk (radius 0.5 m around the goal), else 0 (always ≥ 1
    cell at 0.6 m: the largest centre-free disk of a 0.6 m grid has radius 0.42 m).

    Args:
        pool: Tile pool.
        tile: Tile index, shape (N,), int64.
        xy: Body-centre position [m], shape (N, 2).
        yaw: Heading [rad], shape (N,).
        foot_z: Foot level z_t [m], shape (N,).
        goal_xy: Goal xy [m], shape (N, 2).
        scale: ``leap.constants.FINE`` or ``COARSE``.
        height_clip: Height clip [m].
    """
    return gt_maps_scales(pool, tile, xy, yaw, foot_z, goal_xy, (scale,), height_clip=height_clip)[0]


def gt_maps_scales(
    pool: TilePool,
    tile: torch.Tensor,
    xy: torch.Tensor,
    yaw: torch.Tensor,
    foot_z: torch.Tensor,
    goal_xy: torch.Tensor,
    scales: Sequence[C.BeliefScale],
    *,
    height_clip: float,
) -> list[torch.Tensor]:
    """:func:`gt_maps` of several scales, one (N, 2, V, V) float32 tensor per scale, in order.

    Scales of one view size V (the fine and coarse views are both 32 × 32) run as one batch of
    (S, N, V, V) points — one lookup instead of one per scale (docs/environment.md "Step cost");
    the values are those of separate :func:`gt_maps` calls, bit for bit. Other mixes run per size.

    Args:
        pool, tile, xy, yaw, foot_z, goal_xy, height_clip: As for :func:`gt_maps`.
        scales: S ≥ 1 belief scales (``leap.constants.FINE``, ``COARSE``).
    """
    if len({s.view for s in scales}) > 1:
        return [
            gt_maps_scales(pool, tile, xy, yaw, foot_z, goal_xy, (s,), height_clip=height_clip)[0]
            for s in scales
        ]
    size = scales[0].view
    c, s = torch.cos(yaw)[:, None, None], torch.sin(yaw)[:, None, None]
    pts = torch.stack(
        [_rotate_offsets(xy, c, s, *_view_offsets(size, sc.resolution, xy.device, xy.dtype)) for sc in scales]
    )  # (S, N, V, V, 2), the view_points of each scale
    n = xy.shape[0]
    h = pool.height_at(tile.expand(len(scales), n), pts, outside=float("-inf")) - foot_z[:, None, None]
    h = h.clamp(-height_clip, height_clip)
    d = pts - goal_xy[:, None, None, :]
    goal = ((d * d).sum(-1) <= C.GOAL_RADIUS**2).float()
    return list(torch.stack([h, goal], dim=2).unbind(0))  # (S, N, 2, V, V): each scale contiguous
