"""The Unitree Go2 MuJoCo model shipped with leap, and the terrain height field it stands on (§12, §13).

The robot is ``leap/go2/data/go2.xml`` (primitive collision geoms, position servos, a ``stand``
keyframe; every figure is cited in that file). :func:`build_model` adds the terrain: a MuJoCo
height field sampled at the cell centres of a project heightmap.

Height-field convention. The project stores heights ``h[iy, ix]`` with cell (ix, iy) covering
[ix·r, (ix+1)·r) × [iy·r, (iy+1)·r) (§1). MuJoCo's hfield is an (nrow, ncol) grid of *vertices*
spanning [−size_x, size_x] × [−size_y, size_y] around the geom, rows along y, with elevation
``size_z · data`` (data normalised to [0, 1]) above ``pos_z``, linearly interpolated in between. We
put vertex (row=iy, col=ix) at the cell centre ((ix + ½)·r, (iy + ½)·r): MuJoCo's surface equals the
heightmap exactly at every cell centre and interpolates linearly across cell borders (a step edge
becomes a one-cell ramp instead of a vertical wall; docs/go2.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any, Final

import numpy as np

from leap import constants as C

MJCF_PATH: Final = resources.files("leap.go2") / "data" / "go2.xml"
"""The packaged Go2 MJCF (no download at run time)."""

LEGS: Final = ("FL", "FR", "RL", "RR")
"""Leg order used for feet, contacts and joints (front-left, front-right, rear-left, rear-right)."""
JOINT_NAMES: Final = tuple(f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "thigh", "calf"))
"""The 12 actuated joints in actuator order."""

STAND_POSE: Final = np.array([0.0, 0.8, -1.5, 0.0, 0.8, -1.5, 0.0, 1.0, -1.5, 0.0, 1.0, -1.5])
"""Default joint angles [rad], shape (12,): IsaacLab UNITREE_GO2_CFG init state (hip 0, thigh 0.8 front /
1.0 rear, calf −1.5); the action is an offset from this pose."""
KP: Final = 25.0
"""Servo stiffness [N·m/rad] (IsaacLab UNITREE_GO2_CFG; also in go2.xml)."""
KD: Final = 0.5
"""Servo damping [N·m·s/rad] (IsaacLab UNITREE_GO2_CFG; also in go2.xml)."""
TORQUE_LIMITS: Final = np.array([23.7, 23.7, 45.43] * 4)
"""Motor torque limits [N·m], shape (12,): hip/thigh 23.7, knee 45.43 (Menagerie go2.xml, Unitree)."""

PUBLISHED_TOTAL_MASS: Final = 15.206408
"""Sum of the Menagerie/URDF link masses [kg]: 6.921 + 4 × (0.678 + 1.152 + 0.241352) (Unitree: ≈ 15 kg)."""
HIP_OFFSET: Final = (0.1934, 0.0465)
"""Hip (abduction) joint position |x|, |y| in the trunk frame [m] (Menagerie/URDF)."""
THIGH_OFFSET_Y: Final = 0.0955
"""Thigh joint lateral offset from the hip joint [m] (Menagerie/URDF)."""
THIGH_LENGTH: Final = 0.213
"""Thigh joint → knee [m] (Menagerie/URDF)."""
CALF_LENGTH: Final = 0.213
"""Knee → foot centre along the calf [m] (Menagerie/URDF)."""
FOOT_OFFSET_X: Final = -0.002
"""Foot centre x offset in the calf frame [m] (Menagerie)."""
FOOT_RADIUS: Final = 0.022
"""Foot sphere radius [m] (Menagerie)."""

PHYSICS_DT: Final = 0.005
"""Physics step [s] (mjlab / IsaacLab velocity tasks; also the MJCF's timestep)."""
DECIMATION: Final = round(1.0 / (C.LOCO_CONTROL_HZ * PHYSICS_DT))
"""Physics steps per policy step: 4 × 5 ms = 20 ms, i.e. joint targets at 50 Hz (§13)."""

# Sensor layout of go2.xml (sensordata slices), shape per env:
SENSOR_FOOT_TOUCH: Final = slice(0, 4)
"""Normal contact force on each foot [N], (4,)."""
SENSOR_BASE_TOUCH: Final = slice(4, 5)
"""Normal contact force on the trunk/head [N], (1,)."""
SENSOR_THIGH_TOUCH: Final = slice(5, 9)
"""Normal contact force on each thigh [N], (4,)."""
SENSOR_FOOT_POS: Final = slice(9, 21)
"""Foot centres in the world frame [m], (4 × 3,)."""
SENSOR_FOOT_VEL: Final = slice(21, 33)
"""Foot linear velocities in the world frame [m/s], (4 × 3,)."""
SENSOR_TORQUE: Final = slice(33, 45)
"""Actuator torques [N·m], (12,)."""
N_SENSORDATA: Final = 45


@dataclass(frozen=True, kw_only=True)
class HeightField:
    """A project heightmap placed in the world (§1 convention, with an offset).

    Attributes:
        heights: Terrain heights [m], shape (H, W), ``heights[iy, ix]``.
        resolution: Cell size r [m].
        origin: World (x, y) of the heightmap's corner [m]; cell (ix, iy) covers
            [ox + ix·r, ox + (ix+1)·r) × [oy + iy·r, oy + (iy+1)·r).
    """

    heights: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights)
        if h.ndim != 2 or min(h.shape) < 2 or not np.isfinite(h).all():
            raise ValueError(f"heights must be a finite (H, W) array with H, W ≥ 2, got shape {h.shape}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be a finite number > 0 m, got {self.resolution}")

    @property
    def extent(self) -> tuple[float, float]:
        """(size_x, size_y) [m]."""
        h, w = self.heights.shape
        return w * self.resolution, h * self.resolution

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Column-model height of the cell containing each point (clamped to the border cells).

        Args:
            x, y: World coordinates [m], any matching shapes.

        Returns:
            Heights [m], same shape as ``x``, float64.
        """
        h, w = self.heights.shape
        ix = np.clip(np.floor((np.asarray(x) - self.origin[0]) / self.resolution), 0, w - 1).astype(np.intp)
        iy = np.clip(np.floor((np.asarray(y) - self.origin[1]) / self.resolution), 0, h - 1).astype(np.intp)
        return np.asarray(self.heights, np.float64)[iy, ix]


def support_field(field: HeightField, radius: float) -> HeightField:
    """The heightmap's maximum over a disc of ``radius`` around each cell: the surface a foot over a
    gap narrower than 2·radius is stepping across (the gap's rim), instead of the gap's floor.

    Used as the reference of the foot-clearance reward (:func:`leap.go2.rewards.foot_clearance`): measured
    against the floor directly below, the clearance target sits inside every pit and beside every plank,
    and the reward pulls swing feet down into the gaps the robot must step over (docs/go2.md).

    Args:
        field: The terrain.
        radius: Disc radius [m] (≥ 0; 0 returns the heights unchanged). Cells whose centres lie within
            ``radius`` of the cell's centre count; the map's border is extended by its edge cells.

    Returns:
        A :class:`HeightField` with the same shape, resolution and origin.
    """
    if not (np.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius must be a finite number ≥ 0 m, got {radius}")
    h = np.asarray(field.heights, np.float64)
    k = int(np.floor(radius / field.resolution + 1e-9))
    if k == 0:
        return HeightField(heights=h.copy(), resolution=field.resolution, origin=field.origin)
    padded = np.pad(h, k, mode="edge")
    out = h.copy()
    rows, cols = h.shape
    for dy in range(-k, k + 1):
        for dx in range(-k, k + 1):
            if dx * dx + dy * dy <= k * k:
                np.maximum(out, padded[k + dy : k + dy + rows, k + dx : k + dx + cols], out=out)
    return HeightField(heights=out, resolution=field.resolution, origin=field.origin)


def build_model(terrain: HeightField | None = None, *, hfield_base: float = 1.0):
    """Compile the Go2 with a terrain: a height field, or a flat ground plane at z = 0.

    Args:
        terrain: The terrain; None → an infinite plane at z = 0.
        hfield_base: Depth of the height field's solid base below its lowest point [m] (> 0).

    Returns:
        ``mujoco.MjModel`` with the hfield geom named ``terrain`` (or plane ``floor``).
    """
    import mujoco

    spec = mujoco.MjSpec.from_string(MJCF_PATH.read_text())
    world = spec.worldbody
    if terrain is None:
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            contype=1,
            conaffinity=2,
            condim=3,
            friction=[1.0, 0.005, 0.0001],
            rgba=[0.55, 0.6, 0.55, 1],
        )
        return spec.compile()
    if not hfield_base > 0:
        raise ValueError(f"hfield_base must be > 0 m, got {hfield_base}")
    h = np.asarray(terrain.heights, np.float64)
    nrow, ncol = h.shape
    r = terrain.resolution
    lo, hi = float(h.min()), float(h.max())
    span = max(hi - lo, 1e-6)
    # Vertices at cell centres: x from ox + r/2 to ox + (W − ½)·r → half-extent (W − 1)·r/2.
    size = [0.5 * (ncol - 1) * r, 0.5 * (nrow - 1) * r, span, hfield_base]
    spec.add_hfield(
        name="terrain",
        size=size,
        nrow=nrow,
        ncol=ncol,
        userdata=((h - lo) / span).astype(np.float32).ravel().tolist(),
    )
    cx = terrain.origin[0] + 0.5 * ncol * r
    cy = terrain.origin[1] + 0.5 * nrow * r
    world.add_geom(
        name="terrain",
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain",
        pos=[cx, cy, lo],
        contype=1,
        conaffinity=2,
        condim=3,
        friction=[1.0, 0.005, 0.0001],
        rgba=[0.55, 0.6, 0.55, 1],
    )
    return spec.compile()


def stand_height(model=None) -> float:
    """Base height [m] at which the lowest foot of the stand pose touches z = 0 (level trunk)."""
    import mujoco

    m = model if model is not None else build_model()
    d = mujoco.MjData(m)
    d.qpos[:] = 0
    d.qpos[3] = 1.0
    d.qpos[7:19] = STAND_POSE
    mujoco.mj_kinematics(m, d)
    feet = np.array([d.site(f"{leg}_foot").xpos[2] for leg in LEGS])
    return float(-feet.min() + FOOT_RADIUS)


def height_at_torch(heights: Any, resolution: float, origin: tuple[float, float], x: Any, y: Any) -> Any:
    """Torch twin of :meth:`HeightField.height_at`: a gather on a device copy of the map.

    Args:
        heights: ``HeightField.heights`` as a tensor, (H, W), on the device of ``x``/``y``.
        resolution: Cell size r [m].
        origin: World (x, y) of the map's corner [m].
        x, y: World coordinates [m], tensors of matching shapes (float32 on the env's device).

    Returns:
        Column-model heights [m], same shape as ``x``, ``heights``' dtype (float32 cells of a float64
        NumPy lookup agree except where a point lies within float32 rounding of a cell border).
    """
    import torch

    h, w = heights.shape
    ix = torch.floor((x - origin[0]) / resolution).clamp(0, w - 1).long()
    iy = torch.floor((y - origin[1]) / resolution).clamp(0, h - 1).long()
    return heights[iy, ix]
