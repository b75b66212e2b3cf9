"""Pan-tilt gimbal, camera pose, depth rendering and point clouds (§6, §7).

Frames (§6, ``leap.camera``): body and camera frames are x forward, y left, z up. The gimbal pans
about the body z axis (positive = left) and then tilts about the panned y axis (negative tilt =
looking down), so the camera-to-body rotation is ``Rz(pan) · Ry(−tilt)`` and the optical axis in
the body frame is (cos pan·cos tilt, sin pan·cos tilt, sin tilt). The camera origin is 0.3 m ahead
of and 0.4 m above the body centre, in the (rolled/pitched) body frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from leap import constants as C
from leap.api import Backend, Scene
from leap.camera import Intrinsics
from leap.learn.env._device import constant

__all__ = [
    "CameraRig",
    "DepthFrame",
    "back_project",
    "camera_pose",
    "gimbal_rotation",
    "integrate_gimbal",
    "optical_axis",
    "sphere_entry",
    "world_directions",
]


def integrate_gimbal(
    pan: torch.Tensor, tilt: torch.Tensor, pan_rate: torch.Tensor, tilt_rate: torch.Tensor, dt: float = C.DT
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Integrate the gimbal rates and clip to pan ∈ [−85°, 85°], tilt ∈ [−60°, 60°] (§6).

    Args:
        pan, tilt: Current angles [rad], shape (N,), float32.
        pan_rate, tilt_rate: Commanded rates [rad/s], shape (N,), float32 (|·| ≤ 0.9).
        dt: Control period [s].

    Returns:
        ``(pan, tilt, rates)``: the new angles [rad], shape (N,), and the rates actually produced
        ((new − old)/dt, zero against a limit) [rad/s], shape (N, 2).
    """
    new_pan = (pan + pan_rate * dt).clamp(-C.PAN_LIMIT, C.PAN_LIMIT)
    new_tilt = (tilt + tilt_rate * dt).clamp(-C.TILT_LIMIT, C.TILT_LIMIT)
    rates = torch.stack([(new_pan - pan) / dt, (new_tilt - tilt) / dt], dim=-1)
    return new_pan, new_tilt, rates


def gimbal_rotation(pan: torch.Tensor, tilt: torch.Tensor) -> torch.Tensor:
    """Camera-to-body rotation Rz(pan)·Ry(−tilt), shape (N, 3, 3), float32 (columns = camera axes)."""
    cp, sp = torch.cos(pan), torch.sin(pan)
    ct, st = torch.cos(tilt), torch.sin(tilt)
    zero = torch.zeros_like(pan)
    # Ry(−tilt) maps x → (cos t, 0, sin t), z → (−sin t, 0, cos t); then Rz(pan).
    x = torch.stack([cp * ct, sp * ct, st], dim=-1)
    y = torch.stack([-sp, cp, zero], dim=-1)
    z = torch.stack([-cp * st, -sp * st, ct], dim=-1)
    return torch.stack([x, y, z], dim=-1)


def optical_axis(pan: torch.Tensor, tilt: torch.Tensor) -> torch.Tensor:
    """The camera x axis (optical axis) in the body frame, shape (N, 3): the first column of
    :func:`gimbal_rotation` (bit-identical), (cos pan·cos tilt, sin pan·cos tilt, sin tilt), at 7
    kernels instead of the full rotation's 16."""
    ct = torch.cos(tilt)
    return torch.stack([torch.cos(pan) * ct, torch.sin(pan) * ct, torch.sin(tilt)], dim=-1)


def camera_pose(
    body_xyz: torch.Tensor, body_rot: torch.Tensor, pan: torch.Tensor, tilt: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera origin and camera-to-world rotation (§6).

    Args:
        body_xyz: Body centre (x, y, z_t) in the world frame [m], shape (N, 3), float32.
        body_rot: Body-to-world rotation, shape (N, 3, 3), float32.
        pan, tilt: Gimbal angles [rad], shape (N,), float32.

    Returns:
        ``(origin, rotation)``: shapes (N, 3) [m] and (N, 3, 3).
    """
    offset = constant(tuple(C.CAMERA_OFFSET), body_xyz.device, body_xyz.dtype)  # cached: no H2D copy
    origin = body_xyz + body_rot @ offset
    return origin, body_rot @ gimbal_rotation(pan, tilt)


def sphere_entry(
    origin: torch.Tensor, dirs: torch.Tensor, centre: torch.Tensor, radius: torch.Tensor
) -> torch.Tensor:
    """Range to the goal sphere along each ray [m]: the entry point, or the exit point for an
    origin inside the sphere; +inf for a miss.

    Args:
        origin: Ray origins [m], shape (N, 3).
        dirs: Unit world directions, shape (N, P, 3).
        centre: Sphere centres [m], shape (N, 3).
        radius: Sphere radii [m], shape (N,).

    Returns:
        t ≥ 0, shape (N, P), float32.
    """
    oc = (centre - origin)[:, None, :]  # (N, 1, 3)
    b = (dirs * oc).sum(-1)  # d·(c − o)
    c = (oc * oc).sum(-1) - (radius * radius)[:, None]  # |c − o|² − R²
    disc = b * b - c
    root = torch.sqrt(disc.clamp_min(0.0))
    t_near, t_far = b - root, b + root
    t = torch.where(t_near >= 0, t_near, t_far)
    return torch.where((disc >= 0) & (t >= 0), t, float("inf"))  # a scalar: no (N, P) fill


def world_directions(rotation: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
    """Camera-frame ray directions turned into the world frame: ``rotation[n] @ directions[p]``.

    Args:
        rotation: Camera-to-world rotations, shape (N, 3, 3), float32.
        directions: Ray directions in the camera frame (x forward, y left, z up), shape (P, 3).

    Returns:
        World directions, shape (N, P, 3).
    """
    return torch.einsum("nij,pj->npi", rotation, directions)


def back_project(origin: torch.Tensor, dirs: torch.Tensor, rng: torch.Tensor) -> torch.Tensor:
    """World points ``origin + rng · dir`` of the rays (§7), shape (N, P, 3).

    Args:
        origin: Camera origins [m], shape (N, 3).
        dirs: World ray directions (:func:`world_directions`), shape (N, P, 3).
        rng: Range along each ray [m] (z-depth / cos for a z-depth image), shape (N, P).
    """
    return origin[:, None, :] + rng[..., None] * dirs


@dataclass(eq=False)
class DepthFrame:
    """One rendered frame per environment (P rays each).

    Attributes:
        zdepth: Noisy z-depth [m], shape (N, P), float32; +inf for misses (and origin-inside rays).
        points: Terrain points in the world frame [m], shape (N, P, 3), float32 (0 where invalid).
        point_mask: Valid terrain points (hit, range > 0), shape (N, P), bool.
        goal_points: Hit points on the goal sphere [m], shape (N, P, 3), float32 (0 where none).
        goal_mask: Rays that hit the goal marker before the terrain, shape (N, P), bool.
    """

    zdepth: torch.Tensor
    points: torch.Tensor
    point_mask: torch.Tensor
    goal_points: torch.Tensor
    goal_mask: torch.Tensor


class CameraRig:
    """Ray directions of the camera plus the raycast and point-cloud pipeline (§7).

    Args:
        intrinsics: Camera model (``leap.camera.D435`` or a smaller image for CPU runs).
        device: Torch device.
    """

    def __init__(self, intrinsics: Intrinsics, device: torch.device | str = "cpu") -> None:
        self.intrinsics = intrinsics
        self.directions_np = intrinsics.directions()  # (P, 3) float32, camera frame
        self.directions = torch.as_tensor(self.directions_np, device=device)
        self.cos = self.directions[:, 0].clone()  # z-depth = range · cos(angle to the optical axis)

    @property
    def num_rays(self) -> int:
        return int(self.directions.shape[0])

    def range_noise(
        self, n: int, generator: torch.Generator, *, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Standard-normal range noise of ``n`` images, shape (n, P), float32, on the rig's device:
        the one draw :meth:`render` makes from ``generator`` (``out``: draw it into that buffer, the
        same numbers; what a CUDA graph of the step reads)."""
        if out is not None:
            return torch.randn((n, self.num_rays), generator=generator, out=out)
        return torch.randn(
            (n, self.num_rays), generator=generator, device=self.directions.device, dtype=torch.float32
        )

    def raycast(
        self,
        backend: Backend,
        scene: Scene,
        tile: torch.Tensor,
        origin: torch.Tensor,
        rotation: torch.Tensor,
        goals: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Backend raycast with torch in and out (NumPy at the boundary for NumPy-only backends).

        Returns:
            ``(ranges [m], goal_hit)``, shapes (N, P), float32 / bool, on ``origin.device``.
        """
        if backend.accepts_torch:
            return backend.raycast(
                scene, tile, origin, rotation, self.directions, goals, max_range=self.intrinsics.max_range
            )
        ranges, hit = backend.raycast(
            scene,
            tile.cpu().numpy(),
            origin.cpu().numpy(),
            rotation.cpu().numpy(),
            self.directions_np,
            goals.cpu().numpy(),
            max_range=self.intrinsics.max_range,
        )
        dev = origin.device
        return torch.from_numpy(np.asarray(ranges)).to(dev), torch.from_numpy(np.asarray(hit)).to(dev)

    def render(
        self,
        backend: Backend,
        scene: Scene,
        tile: torch.Tensor,
        origin: torch.Tensor,
        rotation: torch.Tensor,
        goals: torch.Tensor,
        generator: torch.Generator,
        *,
        noise: torch.Tensor | None = None,
    ) -> DepthFrame:
        """Render depth, add range noise, and back-project to world points (§7).

        Range noise N(0, σ²) with σ = 0.004·z² is added to the exact z-depth z = range·cos; the
        noisy point is origin + (z_noisy / cos)·d_world. Misses (+inf) and rays whose origin is
        inside the terrain (range 0) give no point. Goal points are the sphere entries of rays with
        the goal bit (exact, no noise: the belief only counts them per cell).

        Args:
            backend, scene: Backend and its scene of the tile pool.
            tile: Tile index per environment, shape (N,), int64.
            origin: Camera origins [m], shape (N, 3), float32.
            rotation: Camera-to-world rotations, shape (N, 3, 3), float32.
            goals: Goal sphere (centre xyz, radius) [m], shape (N, 4), float32.
            generator: Torch generator of the sensor noise (on ``origin.device``).
            noise: Standard-normal range noise, shape (N, P), float32, used instead of drawing it
                from ``generator`` (which is then left untouched): the caller made the same draw
                earlier, :meth:`range_noise` (a CUDA graph of the step reads it from a static buffer).
        """
        ranges, goal_hit = self.raycast(backend, scene, tile, origin, rotation, goals)
        dirs = world_directions(rotation, self.directions)  # (N, P, 3) world
        # Fill values as Python scalars: torch.where then fills a 0-dim tensor instead of a
        # full-size zeros_like/full_like (same values and launch count, no (N, P) write).
        valid = torch.isfinite(ranges) & (ranges > 0)
        z = torch.where(valid, ranges, 0.0) * self.cos
        if noise is None:
            noise = self.range_noise(z.shape[0], generator)
        elif noise.shape != z.shape or noise.dtype != z.dtype or noise.device != z.device:
            raise ValueError(
                f"noise must be {z.dtype} of shape {tuple(z.shape)} on {z.device}, "
                f"got {noise.dtype} {tuple(noise.shape)} on {noise.device}"
            )
        z_noisy = (z + C.DEPTH_NOISE_COEF * z * z * noise).clamp_min(0.0)
        rng = z_noisy / self.cos
        points = back_project(origin, dirs, rng)
        points = torch.where(valid[..., None], points, 0.0)
        zdepth = torch.where(valid, z_noisy, float("inf"))
        t_goal = sphere_entry(origin, dirs, goals[:, :3], goals[:, 3])
        goal_mask = goal_hit & torch.isfinite(t_goal)
        t_goal = torch.where(goal_mask, t_goal, 0.0)
        goal_points = back_project(origin, dirs, t_goal)
        return DepthFrame(
            zdepth=zdepth, points=points, point_mask=valid, goal_points=goal_points, goal_mask=goal_mask
        )
