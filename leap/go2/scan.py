"""Height scans of π_loco (§13), computed from a heightmap, yaw-aligned with the base.

- Critic: a 17 × 8 grid covering 1.6 m (x, forward) × 0.7 m (y, left) at 0.1 m, centred on the base:
  x ∈ {−0.8, −0.7, …, 0.8}, y ∈ {−0.35, −0.25, …, 0.35} — 136 points.
- Actor: a 19-point T: a 7-point lateral bar under the base (y ∈ {−0.3, …, 0.3} at x = 0) and a
  12-point forward strip at arc length s ∈ {0.1, …, 1.2} m along the *commanded path* — the unicycle
  arc that the twist (v, ψ̇) would trace (a straight line for ψ̇ = 0, behind the robot for v < 0).
  For |v| < 0.2 m/s the arc is drawn with speed ±0.2 m/s so it stays informative while turning on
  the spot.

Points are rotated by the base yaw only (roll/pitch ignored, as in legged_gym/IsaacLab's
``ray_alignment="yaw"``). The scan value is the terrain height relative to the base's nominal
foot level, ``h(p) − (z_base − z_nominal)``, clipped to ±1 m: 0 on flat ground at the stand height,
negative in pits, positive on steps up.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np

from leap import constants as C
from leap.go2.model import HeightField, height_at_torch

CRITIC_SHAPE: Final = C.LOCO_CRITIC_SCAN_SHAPE
"""Critic grid (nx, ny) (§13)."""
CRITIC_SPACING: Final = C.LOCO_CRITIC_SCAN_SPACING
"""Critic grid spacing [m] (§13)."""
ACTOR_POINTS: Final = C.LOCO_ACTOR_SCAN_POINTS
"""Points in the actor's T-shape (§13)."""
BAR_Y: Final = np.round(np.arange(-3, 4) * 0.1, 10)
"""Lateral bar offsets [m], shape (7,)."""
STRIP_S: Final = np.round(np.arange(1, 13) * 0.1, 10)
"""Forward-strip arc lengths [m], shape (12,)."""
MIN_PATH_SPEED: Final = 0.2
"""Speed floor [m/s] used to draw the commanded arc."""
SCAN_CLIP: Final = 1.0
"""Scan values are clipped to ±SCAN_CLIP [m]."""


def critic_pattern() -> np.ndarray:
    """The critic grid in the yaw frame [m], shape (136, 2), float64, x-major (x outer, y inner)."""
    nx, ny = CRITIC_SHAPE
    xs = (np.arange(nx) - (nx - 1) / 2) * CRITIC_SPACING
    ys = (np.arange(ny) - (ny - 1) / 2) * CRITIC_SPACING
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=-1)


def actor_pattern(command: np.ndarray) -> np.ndarray:
    """The actor's T-shape in the yaw frame [m] for each twist command.

    Args:
        command: (v [m/s], ψ̇ [rad/s]), shape (N, 2).

    Returns:
        Points, shape (N, 19, 2), float64: the 7 bar points, then the 12 strip points.
    """
    command = np.asarray(command, np.float64)
    if command.ndim != 2 or command.shape[1] != 2:
        raise ValueError(f"command must have shape (N, 2) = (v, yaw rate), got {command.shape}")
    n = command.shape[0]
    v, w = command[:, 0], command[:, 1]
    sign = np.where(v < 0, -1.0, 1.0)
    speed = np.maximum(np.abs(v), MIN_PATH_SPEED)
    theta = w[:, None] / speed[:, None] * STRIP_S[None, :]  # heading change along the arc [rad]
    small = np.abs(theta) < 1e-6
    safe = np.where(small, 1.0, theta)
    sinc = np.where(small, 1.0 - theta**2 / 6, np.sin(safe) / safe)
    cosc = np.where(small, theta / 2, (1.0 - np.cos(safe)) / safe)
    # Unicycle x(t) = v sin(ωt)/ω, y(t) = v (1 − cos ωt)/ω, reparametrised by arc length s = |v| t.
    strip = np.stack([sign[:, None] * STRIP_S * sinc, sign[:, None] * STRIP_S * cosc], axis=-1)
    bar = np.broadcast_to(np.stack([np.zeros(7), BAR_Y], axis=-1), (n, 7, 2))
    return np.concatenate([bar, strip], axis=1)


def scan_points(base_xy: np.ndarray, yaw: np.ndarray, pattern: np.ndarray) -> np.ndarray:
    """Rotate a yaw-frame pattern by the base yaw and translate it to the base: world xy [m].

    Args:
        base_xy: Base position [m], shape (N, 2).
        yaw: Base yaw ψ [rad], shape (N,).
        pattern: Offsets in the yaw frame [m], shape (K, 2) or (N, K, 2).

    Returns:
        World points [m], shape (N, K, 2), float64.
    """
    base_xy = np.asarray(base_xy, np.float64)
    yaw = np.asarray(yaw, np.float64)
    if base_xy.ndim != 2 or base_xy.shape[1] != 2:
        raise ValueError(f"base_xy must have shape (N, 2), got {base_xy.shape}")
    if yaw.shape != (base_xy.shape[0],):
        raise ValueError(f"yaw must have shape ({base_xy.shape[0]},), got {yaw.shape}")
    pattern = np.asarray(pattern, np.float64)
    if pattern.ndim == 2:
        pattern = np.broadcast_to(pattern, (base_xy.shape[0], *pattern.shape))
    if pattern.ndim != 3 or pattern.shape[0] != base_xy.shape[0] or pattern.shape[2] != 2:
        raise ValueError(f"pattern must have shape (K, 2) or (N, K, 2), got {pattern.shape}")
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px, py = pattern[..., 0], pattern[..., 1]
    return np.stack([base_xy[:, None, 0] + c * px - s * py, base_xy[:, None, 1] + s * px + c * py], axis=-1)


def height_scan(
    field: HeightField, base_pos: np.ndarray, yaw: np.ndarray, pattern: np.ndarray, *, nominal_height: float
) -> np.ndarray:
    """Scan values at yaw-aligned pattern points: ``clip(h(p) − (z_base − nominal_height), ±1)``.

    Args:
        field: Heightmap (column model: the height of the cell containing each point).
        base_pos: Base position [m], shape (N, 3).
        yaw: Base yaw [rad], shape (N,).
        pattern: Yaw-frame offsets [m], shape (K, 2) or (N, K, 2).
        nominal_height: Base height above the feet when standing [m].

    Returns:
        Relative heights [m], shape (N, K), float32.
    """
    base_pos = np.asarray(base_pos, np.float64)
    if base_pos.ndim != 2 or base_pos.shape[1] != 3:
        raise ValueError(f"base_pos must have shape (N, 3), got {base_pos.shape}")
    pts = scan_points(base_pos[:, :2], yaw, pattern)
    h = field.height_at(pts[..., 0], pts[..., 1])
    rel = h - (base_pos[:, 2:3] - nominal_height)
    return np.clip(rel, -SCAN_CLIP, SCAN_CLIP).astype(np.float32)


# -- torch twins (the environment, :mod:`leap.go2.env`) ----------------------------------------------
def actor_pattern_torch(command: Any) -> Any:
    """Torch twin of :func:`actor_pattern`: (N, 2) command tensor → (N, 19, 2) points [m], its dtype/device."""
    import torch

    if command.ndim != 2 or command.shape[1] != 2:
        raise ValueError(f"command must have shape (N, 2) = (v, yaw rate), got {tuple(command.shape)}")
    n = command.shape[0]
    s = torch.as_tensor(STRIP_S, dtype=command.dtype, device=command.device)
    v, w = command[:, 0], command[:, 1]
    sign = torch.where(v < 0, -1.0, 1.0).to(command.dtype)
    speed = v.abs().clamp(min=MIN_PATH_SPEED)
    theta = w[:, None] / speed[:, None] * s[None, :]
    small = theta.abs() < 1e-6
    safe = torch.where(small, torch.ones_like(theta), theta)
    sinc = torch.where(small, 1.0 - theta**2 / 6, torch.sin(safe) / safe)
    cosc = torch.where(small, theta / 2, (1.0 - torch.cos(safe)) / safe)
    strip = torch.stack([sign[:, None] * s * sinc, sign[:, None] * s * cosc], dim=-1)
    bar_y = torch.as_tensor(BAR_Y, dtype=command.dtype, device=command.device)
    bar = torch.stack([torch.zeros_like(bar_y), bar_y], dim=-1).expand(n, 7, 2)
    return torch.cat([bar, strip], dim=1)


def scan_points_torch(base_xy: Any, yaw: Any, pattern: Any) -> Any:
    """Torch twin of :func:`scan_points`: base_xy (N, 2), yaw (N,), pattern (K, 2) or (N, K, 2) → (N, K, 2) [m]."""
    import torch

    n = base_xy.shape[0]
    if base_xy.ndim != 2 or base_xy.shape[1] != 2:
        raise ValueError(f"base_xy must have shape (N, 2), got {tuple(base_xy.shape)}")
    if tuple(yaw.shape) != (n,):
        raise ValueError(f"yaw must have shape ({n},), got {tuple(yaw.shape)}")
    if pattern.ndim == 2:
        pattern = pattern.expand(n, *pattern.shape)
    if pattern.ndim != 3 or pattern.shape[0] != n or pattern.shape[2] != 2:
        raise ValueError(f"pattern must have shape (K, 2) or (N, K, 2), got {tuple(pattern.shape)}")
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    px, py = pattern[..., 0], pattern[..., 1]
    return torch.stack([base_xy[:, None, 0] + c * px - s * py, base_xy[:, None, 1] + s * px + c * py], dim=-1)


def height_scan_torch(
    heights: Any,
    resolution: float,
    origin: tuple[float, float],
    base_pos: Any,
    yaw: Any,
    pattern: Any,
    *,
    nominal_height: float,
) -> Any:
    """Torch twin of :func:`height_scan` on a device copy of the map.

    Args:
        heights: The heightmap ``HeightField.heights`` as a tensor, (H, W) [m], on the inputs' device.
        resolution: Cell size [m].
        origin: World (x, y) of the map's corner [m].
        base_pos: Base position [m], (N, 3).
        yaw: Base yaw [rad], (N,).
        pattern: Yaw-frame offsets [m], (K, 2) or (N, K, 2).
        nominal_height: Base height above the feet when standing [m].

    Returns:
        Relative heights [m], (N, K), in ``base_pos``' dtype.
    """
    if base_pos.ndim != 2 or base_pos.shape[1] != 3:
        raise ValueError(f"base_pos must have shape (N, 3), got {tuple(base_pos.shape)}")
    pts = scan_points_torch(base_pos[:, :2], yaw, pattern)
    h = height_at_torch(heights, resolution, origin, pts[..., 0], pts[..., 1]).to(base_pos.dtype)
    rel = h - (base_pos[:, 2:3] - nominal_height)
    return rel.clamp(-SCAN_CLIP, SCAN_CLIP)
