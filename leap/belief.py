"""Belief maps from real depth frames (§7, §8): :class:`BeliefMapper`.

The simulator turns each rendered depth image into world points (``CameraRig.render``) and
integrates them into the fine and coarse belief grids (``Backend.belief_update``), whose
yaw-aligned views are the policy's ``bm_fine`` / ``bm_coarse`` observation (``NavEnv._observe``).
:class:`BeliefMapper` runs the same pipeline on frames from anywhere — a real depth camera, a
recorded robot log, another simulator — so a trained policy can be driven from them::

    from leap.belief import BeliefMapper, PinholeCamera

    mapper = BeliefMapper(PinholeCamera(fx=385.0, fy=385.0, cx=319.5, cy=239.5, width=640, height=480))
    obs = mapper.update(depth, cam_position, cam_rotation, body_xy=xy, body_yaw=yaw, foot_z=z)
    obs["bm_fine"], obs["bm_coarse"]  # (5, 32, 32) float32 torch tensors: μ̂, σ̂, n_c, n_g, n_v

Conventions (the simulator's, ``leap.camera`` and ``leap.learn.env.camera``):

* **World frame**: z up, metres; the same frame for the camera pose and the body pose.
* **Camera frame**: x forward (the optical axis), y left, z up. ``rotation`` is camera-to-world
  (its columns are the camera's forward, left and up axes in the world). A pose in the optical
  frame of OpenCV/ROS (x right, y down, z forward) converts with :func:`rotation_from_optical`.
* **Pixels**: row 0 at the top, column 0 at the left; pixel (row, col) has its centre at
  (row, col) in the pinhole model ``x = (col − cx)/fx``, ``y = (row − cy)/fy`` (OpenCV's
  convention), i.e. the camera-frame ray ``(1, −(col − cx)/fx, −(row − cy)/fy)``.
  ``PinholeCamera.from_intrinsics(leap.camera.D435)`` gives the simulator's rays bit for bit
  (cx = W/2 − ½, cy = H/2 − ½).
* **Depth**: metres along the optical axis (``depth_kind="axis"``: the z-depth of the RealSense
  D435 and of the simulator's ``DepthFrame.zdepth``) or along the pixel's ray
  (``depth_kind="ray"``: Euclidean range from the camera centre). NaN, 0 and +inf mean no return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap.api import ROTATION_TOL, Backend, BeliefState, get_backend
from leap.camera import Intrinsics
from leap.learn.env.camera import back_project, world_directions
from leap.learn.env.observations import belief_view

__all__ = ["DEPTH_KINDS", "OPTICAL_TO_CAMERA", "BeliefMapper", "PinholeCamera", "rotation_from_optical"]

DEPTH_KINDS = ("axis", "ray")
"""``depth_kind`` values: metres along the optical axis (z-depth, the D435 and the simulator) or
along each pixel's ray (range)."""

OPTICAL_TO_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation from the optical frame (x right, y down, z forward) to the simulator's camera frame
(x forward, y left, z up): ``v_camera = OPTICAL_TO_CAMERA @ v_optical``."""


def rotation_from_optical(rotation: Any) -> np.ndarray:
    """Camera-to-world rotation in this module's camera frame from an optical-frame one
    (OpenCV/ROS ``*_optical_frame``: x right, y down, z forward), shape (..., 3, 3), float64:
    ``R_camera = R_optical · OPTICAL_TO_CAMERAᵀ``."""
    r = np.asarray(rotation, np.float64)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got {r.shape}")
    return r @ OPTICAL_TO_CAMERA.T


@dataclass(frozen=True, kw_only=True)
class PinholeCamera:
    """Pinhole intrinsics of a depth image (no distortion: rectify first).

    Attributes:
        fx, fy: Focal lengths [px] along columns and rows, > 0.
        cx, cy: Principal point [px] (column, row); pixel centres at integer coordinates.
        width, height: Image size [px], ≥ 1.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an integer ≥ 1 [px], got {v!r}")
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name} must be a real number [px], got {v!r} ({type(v).__name__})")
            if not math.isfinite(v) or (name in ("fx", "fy") and v <= 0):
                raise ValueError(
                    f"{name} must be a finite number{' > 0' if name in ('fx', 'fy') else ''} [px], got {v}"
                )

    @classmethod
    def from_intrinsics(cls, intrinsics: Intrinsics) -> PinholeCamera:
        """The simulator's camera (``leap.camera.Intrinsics``, e.g. ``D435``): rays through pixel
        centres around the image centre, so cx = W/2 − ½, cy = H/2 − ½."""
        if not isinstance(intrinsics, Intrinsics):
            raise TypeError(f"intrinsics must be a leap.camera.Intrinsics, got {type(intrinsics).__name__}")
        w, h = intrinsics.width, intrinsics.height
        return cls(fx=intrinsics.fx, fy=intrinsics.fy, cx=w / 2 - 0.5, cy=h / 2 - 0.5, width=w, height=h)

    def directions(self) -> np.ndarray:
        """Unit ray directions in the camera frame (x forward, y left, z up), shape (H·W, 3),
        float32, row-major (ray p = row · W + col) — computed as ``Intrinsics.directions`` does."""
        u = np.arange(self.width, dtype=np.float64) - self.cx
        v = np.arange(self.height, dtype=np.float64) - self.cy
        vv, uu = np.meshgrid(v, u, indexing="ij")
        d = np.stack([np.ones_like(uu), -uu / self.fx, -vv / self.fy], axis=-1).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return d.astype(np.float32)


class BeliefMapper:
    """The policy's belief-map observation (``bm_fine``, ``bm_coarse``) from depth frames and poses.

    Keeps the fine and coarse belief grids across frames exactly as ``NavEnv`` does: each
    :meth:`update` back-projects one frame to world points (as ``CameraRig.render``), then runs
    the backend's §8 step on both grids — scroll to keep the body in the centre cell, decay,
    diffusion, scatter of the points and goal hits, visit — and returns the yaw-aligned views.
    The first update after construction or :meth:`reset` starts from empty grids centred on the
    body (``belief_reset``), like the first frame of an episode. Call it once per control step
    (dt = 0.1 s): the decay α is per update.

    Args:
        camera: The depth image's intrinsics: a :class:`PinholeCamera`, or a
            ``leap.camera.Intrinsics`` (the simulator's cameras; :meth:`PinholeCamera.from_intrinsics`).
        depth_kind: 'axis' (metres along the optical axis, z-depth: D435, simulator) or 'ray'
            (metres along each pixel's ray).
        max_range: Optional depth clip [m]: returns farther than this range along the ray are
            dropped (the simulator's raycast has none beyond ``Intrinsics.max_range`` = 10 m, but
            keeps the noisy ones its noise pushes past it; default None keeps every return).
        backend: Backend (or name) of the belief ops (``leap.get_backend``; default ``$LEAP_BACKEND``,
            else 'numpy').
        device: Torch device of the back-projection and of the returned maps.

    Raises:
        TypeError, ValueError: a bad argument (the message names it).
    """

    def __init__(
        self,
        camera: PinholeCamera | Intrinsics,
        *,
        depth_kind: str = "axis",
        max_range: float | None = None,
        backend: Backend | str | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        if isinstance(camera, Intrinsics):
            camera = PinholeCamera.from_intrinsics(camera)
        if not isinstance(camera, PinholeCamera):
            raise TypeError(
                f"camera must be a leap.belief.PinholeCamera or leap.camera.Intrinsics, got {type(camera).__name__}"
            )
        if depth_kind not in DEPTH_KINDS:
            raise ValueError(
                f"depth_kind must be one of {', '.join(map(repr, DEPTH_KINDS))}; got {depth_kind!r}"
            )
        if max_range is not None and not (isinstance(max_range, (int, float)) and 0 < max_range < math.inf):
            raise ValueError(f"max_range must be None or a finite number > 0 [m], got {max_range!r}")
        self.camera = camera
        self.depth_kind = depth_kind
        self.max_range = None if max_range is None else float(max_range)
        self.backend = backend if isinstance(backend, Backend) else get_backend(backend)
        self.device = torch.empty(0, device=device).device
        self.directions = torch.as_tensor(camera.directions(), device=self.device)  # (P, 3) camera frame
        self.cos = self.directions[:, 0].clone()  # z-depth = range · cos (as CameraRig)
        self._states: dict[str, BeliefState] | None = None
        self._batched: bool | None = None
        self._pending: torch.Tensor | None = None  # (B,) rows to clear and recentre at the next update

    # -- state ----------------------------------------------------------------------------------
    @property
    def num_envs(self) -> int | None:
        """Batch size B of the grids (1 for unbatched frames); None before the first update."""
        return None if self._states is None else self._states["fine"].num_envs

    @property
    def states(self) -> dict[str, BeliefState]:
        """The backend's belief states, ``{"fine": ..., "coarse": ...}`` (read only; after an update)."""
        if self._states is None:
            raise RuntimeError("no belief grids yet: call update() with a first frame")
        return self._states

    def reset(self, mask: Any = None) -> None:
        """Forget the maps. ``mask`` None: everything (the next update may change the batch size);
        else a (B,) bool array: only those rows restart (empty, centred on the body) at the next
        update — e.g. a new episode in one of B robots."""
        if mask is None:
            self._states, self._batched, self._pending = None, None, None
            return
        if self._states is None:
            return  # nothing kept yet: the next update starts fresh anyway
        b = self.num_envs
        m = torch.as_tensor(np.asarray(mask) if not isinstance(mask, torch.Tensor) else mask)
        if m.dtype != torch.bool or tuple(m.shape) != (b,):
            raise ValueError(
                f"mask must be a bool array of shape ({b},) (one per row of the batch), got "
                f"{str(m.dtype).removeprefix('torch.')} {tuple(m.shape)}"
            )
        self._pending = self._pending | m.to(self.device)

    # -- frames ---------------------------------------------------------------------------------
    def points(
        self, depth: Any, position: Any, rotation: Any, *, goal_mask: Any = None, goal_depth: Any = None
    ) -> dict[str, torch.Tensor]:
        """Back-project frames to the world points ``Backend.belief_update`` takes (batched, (B, ...)).

        Returns ``points`` (B, P, 3), ``point_mask`` (B, P), ``goal_points`` (B, P, 3), ``goal_mask``
        (B, P) as torch tensors on :attr:`device` — the fields of the simulator's ``DepthFrame``.
        Arguments as for :meth:`update`.
        """
        frame, _ = self._frames(depth, position, rotation, goal_mask, goal_depth)
        return frame

    def update(
        self,
        depth: Any,
        position: Any,
        rotation: Any,
        *,
        body_xy: Any,
        body_yaw: Any,
        foot_z: Any,
        goal_mask: Any = None,
        goal_depth: Any = None,
    ) -> dict[str, torch.Tensor]:
        """Integrate one frame (or one frame per robot of a batch) and return the belief views.

        Args:
            depth: Depth image [m], shape (H, W), or (B, H, W) for a batch, floating point;
                NaN, 0 or +inf = no return; along the optical axis or the ray (``depth_kind``).
            position: Camera centre in the world [m], shape (3,) or (B, 3).
            rotation: Camera-to-world rotation (columns: camera forward, left, up), shape (3, 3)
                or (B, 3, 3), orthonormal with det +1 (within ``leap.api.ROTATION_TOL``).
            body_xy: Body-centre position in the world [m], shape (2,) or (B, 2): the grids
                recentre on it and the views are centred on it.
            body_yaw: Body heading ψ [rad] (x forward of the views), scalar or shape (B,).
            foot_z: Foot level z_t in the world [m] (μ̂ is relative to it), scalar or (B,).
            goal_mask: Optional bool image, the shape of ``depth``: pixels that see the goal marker.
            goal_depth: Optional depth of the goal marker [m] at those pixels (same kind and shape
                as ``depth``; the simulator's marker is not in its depth image, whose pixels show
                the terrain behind it). Without it the goal points are the depth image's points
                at the goal pixels, and those pixels are not used as terrain (the marker is no
                terrain, §7).

        Returns:
            ``{"bm_fine": ..., "bm_coarse": ...}``, each float32 on :attr:`device`, shape
            (5, 32, 32) — or (B, 5, 32, 32) for batched input — channels μ̂ [m], σ̂ [m], n_c, n_g,
            n_v, the environment's ``obs["bm_fine"]`` / ``obs["bm_coarse"]``.
        """
        frame, (batched, b) = self._frames(depth, position, rotation, goal_mask, goal_depth)
        xy = self._pose("body_xy", body_xy, (2,), batched, b)
        yaw = self._pose("body_yaw", body_yaw, (), batched, b)
        z = self._pose("foot_z", foot_z, (), batched, b)
        if self._states is not None and (self.num_envs != b or self._batched != batched):
            raise ValueError(
                f"depth must have the batch of the frames so far ({self._describe()}), got "
                f"{self._describe(batched, b)}; call reset() to start over with another batch"
            )
        if self._states is None:
            like = torch.zeros(1, device=self.device) if self.backend.accepts_torch else None
            self._states = {
                name: self.backend.belief_init(b, scale, like=like)
                for name, scale in (("fine", C.FINE), ("coarse", C.COARSE))
            }
            self._batched = batched
            self._pending = torch.ones(b, dtype=torch.bool, device=self.device)
        arrays = dict(agent_xy=xy, **frame)
        pending = self._pending
        if not self.backend.accepts_torch:
            arrays = {k: v.cpu().numpy() for k, v in arrays.items()}
            pending = pending.cpu().numpy()
        for state in self._states.values():
            if pending.any():  # the first frame of an episode (NavEnv._sense with reset)
                self.backend.belief_reset(state, pending, arrays["agent_xy"])
            self.backend.belief_update(state, **arrays)
        self._pending = torch.zeros_like(self._pending)
        return self._views(xy, yaw, z)

    def view(self, *, body_xy: Any, body_yaw: Any, foot_z: Any) -> dict[str, torch.Tensor]:
        """The belief views at a body pose without integrating a frame (shapes as :meth:`update`)."""
        b, batched = self.num_envs, self._batched
        if b is None:
            raise RuntimeError("no belief grids yet: call update() with a first frame")
        xy = self._pose("body_xy", body_xy, (2,), batched, b)
        return self._views(
            xy, self._pose("body_yaw", body_yaw, (), batched, b), self._pose("foot_z", foot_z, (), batched, b)
        )

    # -- helpers --------------------------------------------------------------------------------
    def _views(self, xy: torch.Tensor, yaw: torch.Tensor, z: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {f"bm_{name}": belief_view(self.backend, s, xy, yaw, z) for name, s in self.states.items()}
        return out if self._batched else {k: v[0] for k, v in out.items()}

    def _describe(self, batched: bool | None = None, b: int | None = None) -> str:
        batched, b = (self._batched, self.num_envs) if b is None else (batched, b)
        return f"batched (B = {b}, H, W)" if batched else "one (H, W) image"

    def _frames(self, depth, position, rotation, goal_mask, goal_depth):
        cam = self.camera
        hw = (cam.height, cam.width)
        d = _tensor("depth", depth, self.device, floating=True)
        if d.dim() not in (2, 3) or tuple(d.shape[-2:]) != hw:
            raise ValueError(
                f"depth must have shape (H, W) = {hw} or (B, {hw[0]}, {hw[1]}) (the camera's "
                f"height × width), got {tuple(d.shape)}"
            )
        batched = d.dim() == 3
        b = int(d.shape[0]) if batched else 1
        d = d.reshape(b, -1).to(torch.float32)
        if bool((d < 0).any()):
            raise ValueError(f"depth must be ≥ 0 [m] (NaN, 0 or +inf for no return); min {float(d.min()):g}")
        if bool((d == -math.inf).any()):
            raise ValueError("depth must not contain -inf (NaN, 0 or +inf for no return)")
        origin = self._pose("position", position, (3,), batched, b)
        rot = self._pose("rotation", rotation, (3, 3), batched, b)
        _check_rotation(rot)
        dirs = world_directions(rot, self.directions)  # (B, P, 3), as CameraRig.render
        valid = torch.isfinite(d) & (d > 0)
        rng = self._range(torch.where(valid, d, 0.0))
        if self.max_range is not None:
            valid = valid & (rng <= self.max_range)
        gmask = torch.zeros_like(valid)
        if goal_mask is not None:
            gm = _tensor("goal_mask", goal_mask, self.device)
            if gm.dtype != torch.bool:
                raise TypeError(
                    f"goal_mask must be a bool image, got dtype {str(gm.dtype).removeprefix('torch.')}"
                )
            want = ((b,) if batched else ()) + hw
            if tuple(gm.shape) != want:
                raise ValueError(f"goal_mask must have the shape of depth, {want}, got {tuple(gm.shape)}")
            gmask = gm.reshape(b, -1)
        if goal_depth is not None:
            if goal_mask is None:
                raise ValueError("goal_depth needs goal_mask (the pixels that see the goal marker)")
            gd = _tensor("goal_depth", goal_depth, self.device, floating=True)
            if tuple(gd.shape) != tuple(gm.shape):
                raise ValueError(
                    f"goal_depth must have the shape of depth, {tuple(gm.shape)}, got {tuple(gd.shape)}"
                )
            gd = gd.reshape(b, -1).to(torch.float32)
            if bool((gd < 0).any()):
                raise ValueError(f"goal_depth must be ≥ 0 [m] (NaN for none), min {float(gd.min()):g}")
            gvalid = gmask & torch.isfinite(gd) & (gd > 0)
            grng = self._range(torch.where(gvalid, gd, 0.0))
            if self.max_range is not None:
                gvalid = gvalid & (grng <= self.max_range)
            goal_points = back_project(origin, dirs, grng)
        else:  # the marker is seen in the depth image: its points are goal hits, not terrain
            gvalid = gmask & valid
            valid = valid & ~gmask
            goal_points = back_project(origin, dirs, rng)
        points = torch.where(valid[..., None], back_project(origin, dirs, rng), 0.0)
        goal_points = torch.where(gvalid[..., None], goal_points, 0.0)
        frame = dict(points=points, point_mask=valid, goal_points=goal_points, goal_mask=gvalid)
        return frame, (batched, b)

    def _range(self, depth: torch.Tensor) -> torch.Tensor:
        """Range along the ray [m] of a (B, P) depth (0 where none): z-depth / cos as CameraRig."""
        return depth / self.cos if self.depth_kind == "axis" else depth

    def _pose(self, name: str, x: Any, shape: tuple[int, ...], batched: bool, b: int) -> torch.Tensor:
        """A (B, *shape) float32 tensor of a pose argument, validated (finite, shape)."""
        t = _tensor(name, x, self.device, floating=True, scalars=True)
        want = ((b,) if batched else ()) + shape
        if tuple(t.shape) != want:
            which = (
                "one per frame of the batch"
                if batched
                else ("a scalar: one frame" if not shape else "one frame")
            )
            raise ValueError(f"{name} must have shape {_fmt(want)} ({which}), got shape {tuple(t.shape)}")
        t = t.to(torch.float32)
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name} must be finite, got {t.cpu().numpy()!r}")
        return t.reshape((b, *shape))


def _fmt(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(map(str, shape)) + (",)" if len(shape) == 1 else ")")


def _tensor(
    name: str, x: Any, device: torch.device, *, floating: bool = False, scalars: bool = False
) -> torch.Tensor:
    """``x`` as a torch tensor on ``device`` (NumPy arrays and torch tensors; Python numbers and
    sequences too where ``scalars``), without changing its dtype."""
    if isinstance(x, torch.Tensor):
        t = x.detach()
    elif isinstance(x, np.ndarray) or (scalars and isinstance(x, (int, float, np.number, list, tuple))):
        a = np.asarray(x)
        if a.dtype == object:
            raise TypeError(f"{name} must be numeric, got {x!r}")
        if scalars and a.dtype.kind in "iu":
            a = a.astype(np.float64)
        t = torch.from_numpy(a if a.flags.c_contiguous else a.copy())  # (ascontiguousarray makes 0-d 1-d)
    else:
        kinds = "a number, sequence, " if scalars else ""
        raise TypeError(f"{name} must be {kinds}numpy.ndarray or torch.Tensor, got {type(x).__name__}")
    if floating and not t.dtype.is_floating_point:
        hint = " (convert a uint16 D435 frame with depth · depth_scale)" if name.endswith("depth") else ""
        raise TypeError(
            f"{name} must be floating point [m]{hint}, got dtype {str(t.dtype).removeprefix('torch.')}"
        )
    return t.to(device)


def _check_rotation(rot: torch.Tensor) -> None:
    """ValueError naming ``rotation`` unless each (3, 3) is a proper rotation within ROTATION_TOL."""
    err = (
        (rot.transpose(-1, -2) @ rot - torch.eye(3, dtype=rot.dtype, device=rot.device))
        .abs()
        .amax(dim=(-2, -1))
    )
    det = torch.linalg.det(rot.double())
    k = int(err.argmax())
    if not float(err[k]) <= ROTATION_TOL:
        raise ValueError(
            f"rotation must be orthonormal (max |RᵀR − I| ≤ {ROTATION_TOL:g}); frame {k} has {float(err[k]):.3g}"
        )
    k = int(det.argmin())
    if not float(det[k]) > 0:
        raise ValueError(
            f"rotation must be a proper rotation (det +1, not a reflection); frame {k} has det {float(det[k]):.3g}"
        )
