"""Pinhole camera model of the RealSense D435 (§7).

Camera frame: x forward (optical axis), y left, z up — the robotics convention, so a camera with
identity rotation looks along the body heading. Pixels are row-major, row 0 at the top of the
image, column 0 at its left; ray p = row · W + col passes through the pixel centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from leap import constants as C
from leap._arrays import check_int


@dataclass(frozen=True, kw_only=True)
class Intrinsics:
    """Pinhole intrinsics with rays through pixel centres."""

    width: int = C.CAMERA_WIDTH
    """Image width [px]."""
    height: int = C.CAMERA_HEIGHT
    """Image height [px]."""
    hfov: float = C.CAMERA_HFOV
    """Horizontal field of view [rad]."""
    vfov: float = C.CAMERA_VFOV
    """Vertical field of view [rad]."""
    max_range: float = C.CAMERA_MAX_RANGE
    """Depth clip [m]."""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            check_int(f"{name} [px]", getattr(self, name), minimum=1)
        for name in ("hfov", "vfov", "max_range"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name} must be a real number, got {v!r} ({type(v).__name__})")
        for name in ("hfov", "vfov"):
            v = getattr(self, name)
            if not 0.0 < v < math.pi:
                raise ValueError(f"{name} must be in (0, π) rad, got {v}")
        if not (0.0 < self.max_range < math.inf):
            raise ValueError(f"max_range must be a finite number > 0 [m], got {self.max_range}")

    @property
    def fx(self) -> float:
        """Focal length along columns [px] (≈ 105.38 for the D435 defaults)."""
        return (self.width / 2) / math.tan(self.hfov / 2)

    @property
    def fy(self) -> float:
        """Focal length along rows [px] (≈ 104.63 for the D435 defaults)."""
        return (self.height / 2) / math.tan(self.vfov / 2)

    @property
    def num_rays(self) -> int:
        return self.width * self.height

    def directions(self) -> np.ndarray:
        """Unit ray directions in the camera frame, shape (H·W, 3), float32, row-major."""
        u = np.arange(self.width, dtype=np.float64) + 0.5 - self.width / 2
        v = np.arange(self.height, dtype=np.float64) + 0.5 - self.height / 2
        vv, uu = np.meshgrid(v, u, indexing="ij")
        d = np.stack([np.ones_like(uu), -uu / self.fx, -vv / self.fy], axis=-1).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return d.astype(np.float32)

    def zdepth_factor(self) -> np.ndarray:
        """Per-ray factor cos(angle to the optical axis): z-depth = range · factor, shape (H·W,)."""
        return self.directions()[:, 0].copy()


D435 = Intrinsics()
"""The RealSense D435 of the paper: 200 × 116 px, 87° × 58°, 10 m clip."""
