"""Rasterisation primitives for heightmaps, in metres and independent of the resolution (§1, §2).

A layout is a list of :class:`Op` — a planar :class:`Shape` (rectangle, disk, annulus), a
height :class:`Profile` over it (flat, linear ramp, arch, stairs) and a compositing mode —
written in world metres. :func:`rasterise` draws the ops in order onto a grid of cell centres,
so one layout rasterised at r = 0.025 m and at r = 0.1 m is the same terrain sampled at two
resolutions: cell (ix, iy) takes the value of the layout at its centre ((ix + ½)·r, (iy + ½)·r)
(§1). :func:`evaluate` samples the same layout at arbitrary points (e.g. the ground under the
goal marker).

Profiles depend only on the coordinate ``u`` along a shape's long axis (or on the radius for
disks), so :meth:`Op.flipped` can mirror a whole layout without changing it.

The constructors (:func:`box`, :func:`ramp`, :func:`plank`, :func:`pillar`, :func:`steps`,
:func:`pit`, :func:`moat`, ...) are the vocabulary shared by the navigation families
(:mod:`leap.terrain.families`) and, later, the Go2 locomotion terrains (pits, planks, steps).
:func:`value_noise` gives the smooth height jitter and :func:`inject_pits` the random pits
that every tile receives (§2).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from scipy import ndimage

Mode = Literal["set", "max", "min", "add"]
"""How an op combines with the heights below it: overwrite, raise to, lower to, or add."""

_MODES = ("set", "max", "min", "add")


# ------------------------------------------------------------------------------------------------
# Shapes
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class Rect:
    """A rectangle of ``length`` (along its local u axis) × ``width`` (v axis), rotated by ``angle``.

    Attributes:
        cx, cy: Centre in the world frame [m].
        length: Extent along u = (cos angle, sin angle) [m], > 0.
        width: Extent along v = (−sin angle, cos angle) [m], > 0.
        angle: Direction of the u axis from +x [rad].
    """

    cx: float
    cy: float
    length: float
    width: float
    angle: float = 0.0

    def __post_init__(self) -> None:
        if not (self.length > 0 and self.width > 0):
            raise ValueError(f"Rect length and width must be > 0 m, got {self.length} × {self.width}")

    def local(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local coordinates (u, v) [m] of world points (x, y), relative to the centre."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = x - self.cx, y - self.cy
        return c * dx + s * dy, -s * dx + c * dy

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u, v = self.local(x, y)
        return (np.abs(u) <= 0.5 * self.length) & (np.abs(v) <= 0.5 * self.width)

    def u_unit(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """u / length + ½ ∈ [0, 1] from the start (−u) end to the far (+u) end."""
        return self.local(x, y)[0] / self.length + 0.5

    def bbox(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m]."""
        c, s = abs(math.cos(self.angle)), abs(math.sin(self.angle))
        hx = 0.5 * (self.length * c + self.width * s)
        hy = 0.5 * (self.length * s + self.width * c)
        return self.cx - hx, self.cx + hx, self.cy - hy, self.cy + hy

    def flipped(self, extent: tuple[float, float], flip_x: bool, flip_y: bool) -> Rect:
        cx, cy, a = self.cx, self.cy, self.angle
        if flip_x:
            cx, a = extent[0] - cx, math.pi - a
        if flip_y:
            cy, a = extent[1] - cy, -a
        return replace(self, cx=cx, cy=cy, angle=math.remainder(a, 2 * math.pi))

    def to_json(self) -> dict[str, Any]:
        return {
            "shape": "rect",
            "centre": [self.cx, self.cy],
            "size": [self.length, self.width],
            "angle": self.angle,
        }


@dataclass(frozen=True, kw_only=True)
class Disk:
    """A disk (``inner`` = 0) or an annulus ``inner ≤ ρ ≤ radius`` around (cx, cy) [m]."""

    cx: float
    cy: float
    radius: float
    inner: float = 0.0

    def __post_init__(self) -> None:
        if not (self.radius > 0 and 0 <= self.inner < self.radius):
            raise ValueError(f"Disk needs 0 ≤ inner < radius, got inner={self.inner}, radius={self.radius}")

    def rho(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.hypot(x - self.cx, y - self.cy)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        rho = self.rho(x, y)
        return (rho <= self.radius) & (rho >= self.inner)

    def u_unit(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Normalised radius (ρ − inner)/(radius − inner) ∈ [0, 1] (profiles run outwards)."""
        return (self.rho(x, y) - self.inner) / (self.radius - self.inner)

    def bbox(self) -> tuple[float, float, float, float]:
        return self.cx - self.radius, self.cx + self.radius, self.cy - self.radius, self.cy + self.radius

    def flipped(self, extent: tuple[float, float], flip_x: bool, flip_y: bool) -> Disk:
        return replace(
            self, cx=extent[0] - self.cx if flip_x else self.cx, cy=extent[1] - self.cy if flip_y else self.cy
        )

    def to_json(self) -> dict[str, Any]:
        return {"shape": "disk", "centre": [self.cx, self.cy], "radius": self.radius, "inner": self.inner}


Shape = Rect | Disk


def shape_from_json(d: dict[str, Any]) -> Shape:
    """Inverse of ``Rect.to_json`` / ``Disk.to_json``."""
    if d.get("shape") == "rect":
        (cx, cy), (length, width) = d["centre"], d["size"]
        return Rect(cx=cx, cy=cy, length=length, width=width, angle=d.get("angle", 0.0))
    if d.get("shape") == "disk":
        cx, cy = d["centre"]
        return Disk(cx=cx, cy=cy, radius=d["radius"], inner=d.get("inner", 0.0))
    raise ValueError(f"unknown shape record {d!r}; expected 'shape' to be 'rect' or 'disk'")


# ------------------------------------------------------------------------------------------------
# Height profiles (functions of u ∈ [0, 1] along the shape)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class Flat:
    """Constant height z [m]."""

    z: float

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return np.full(np.shape(u), self.z)


@dataclass(frozen=True, kw_only=True)
class Linear:
    """Ramp from z0 at u = 0 to z1 at u = 1 [m]."""

    z0: float
    z1: float

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.z0 + (self.z1 - self.z0) * u


@dataclass(frozen=True, kw_only=True)
class Arch:
    """Parabolic arch: ``z_end`` at both ends, ``z_end + rise`` at u = ½ [m]."""

    z_end: float
    rise: float

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.z_end + self.rise * (1.0 - (2.0 * u - 1.0) ** 2)


@dataclass(frozen=True, kw_only=True)
class Stairs:
    """``n`` equal treads from z0 (first tread) to z1 (last tread) [m]."""

    z0: float
    z1: float
    n: int

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"Stairs needs n ≥ 1 treads, got {self.n}")

    def __call__(self, u: np.ndarray) -> np.ndarray:
        k = np.clip(np.floor(u * self.n), 0, self.n - 1)
        return self.z0 + (self.z1 - self.z0) * (k / max(self.n - 1, 1))


Profile = Flat | Linear | Arch | Stairs


@dataclass(frozen=True, kw_only=True)
class Op:
    """One drawing operation: heights inside ``shape`` combined with ``profile`` by ``mode``."""

    shape: Shape
    profile: Profile
    mode: Mode = "set"

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {self.mode!r}")

    def flipped(self, extent: tuple[float, float], flip_x: bool, flip_y: bool) -> Op:
        return replace(self, shape=self.shape.flipped(extent, flip_x, flip_y))


# ------------------------------------------------------------------------------------------------
# Constructors: the terrain vocabulary
# ------------------------------------------------------------------------------------------------
def box(
    cx: float, cy: float, length: float, width: float, z: float, *, angle: float = 0.0, mode: Mode = "set"
) -> Op:
    """A flat-topped box or platform of top height z [m] (a raised block when z > 0)."""
    return Op(shape=Rect(cx=cx, cy=cy, length=length, width=width, angle=angle), profile=Flat(z=z), mode=mode)


def ramp(
    cx: float,
    cy: float,
    length: float,
    width: float,
    z0: float,
    z1: float,
    *,
    angle: float = 0.0,
    mode: Mode = "set",
) -> Op:
    """A slope rising linearly from z0 at the −u end to z1 at the +u end [m]."""
    return Op(
        shape=Rect(cx=cx, cy=cy, length=length, width=width, angle=angle),
        profile=Linear(z0=z0, z1=z1),
        mode=mode,
    )


def plank(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    width: float,
    z: float | tuple[float, float],
    *,
    rise: float = 0.0,
    overlap: float = 0.0,
) -> Op:
    """A bridge/plank of ``width`` [m] from (x0, y0) to (x1, y1), extended by ``overlap`` at both ends.

    Args:
        z: Deck height [m]: a constant, or (z at the start, z at the end) for a sloped deck.
        rise: Arch rise at mid-span above a constant deck [m] (0: flat).
    """
    length = math.hypot(x1 - x0, y1 - y0) + 2 * overlap
    rect = Rect(
        cx=0.5 * (x0 + x1), cy=0.5 * (y0 + y1), length=length, width=width, angle=math.atan2(y1 - y0, x1 - x0)
    )
    if isinstance(z, tuple):
        if rise:
            raise ValueError("plank: a sloped deck (z given as a pair) cannot also have a rise")
        return Op(shape=rect, profile=Linear(z0=z[0], z1=z[1]))
    return Op(shape=rect, profile=Arch(z_end=z, rise=rise) if rise else Flat(z=z))


def pillar(cx: float, cy: float, size: float, z: float, *, angle: float = 0.0, round_: bool = False) -> Op:
    """A pillar of top height z [m]: a square of side ``size`` [m], or a disk of diameter ``size``."""
    if round_:
        return Op(shape=Disk(cx=cx, cy=cy, radius=0.5 * size), profile=Flat(z=z), mode="max")
    return Op(shape=Rect(cx=cx, cy=cy, length=size, width=size, angle=angle), profile=Flat(z=z), mode="max")


def steps(
    cx: float, cy: float, length: float, width: float, z0: float, z1: float, n: int, *, angle: float = 0.0
) -> Op:
    """A flight of ``n`` treads from height z0 to z1 [m] along the u axis."""
    return Op(
        shape=Rect(cx=cx, cy=cy, length=length, width=width, angle=angle), profile=Stairs(z0=z0, z1=z1, n=n)
    )


def pit(shape: Shape, depth_z: float) -> Op:
    """A pit: heights inside ``shape`` set to the floor height ``depth_z`` [m]."""
    return Op(shape=shape, profile=Flat(z=depth_z), mode="set")


def moat(cx: float, cy: float, inner: float, width: float, depth_z: float) -> Op:
    """A ring-shaped moat of inner radius ``inner`` and ring ``width`` [m], floor at ``depth_z``."""
    return Op(shape=Disk(cx=cx, cy=cy, radius=inner + width, inner=inner), profile=Flat(z=depth_z))


# ------------------------------------------------------------------------------------------------
# Rasterisation
# ------------------------------------------------------------------------------------------------
def cell_centres(extent: tuple[float, float], resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates of a grid covering ``extent`` (x, y) [m] at ``resolution`` [m].

    Returns:
        xs, shape (W,), and ys, shape (H,), float64 [m]: ``xs[ix] = (ix + ½)·r`` (§1).
    """
    w, h = grid_shape(extent, resolution)[::-1]
    return (np.arange(w) + 0.5) * resolution, (np.arange(h) + 0.5) * resolution


def grid_shape(extent: tuple[float, float], resolution: float) -> tuple[int, int]:
    """(H, W) of the grid covering ``extent`` (x, y) [m]; the extent must be a whole number of cells."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a finite number > 0 m, got {resolution}")
    dims = []
    for size in (extent[1], extent[0]):
        n = round(size / resolution)
        if n < 1 or abs(n * resolution - size) > 1e-9 * max(1.0, size):
            raise ValueError(
                f"resolution {resolution} m must divide the tile extent {extent} m "
                f"into a whole number of cells (e.g. 0.025, 0.05, 0.1, 0.2)"
            )
        dims.append(n)
    return dims[0], dims[1]


def _apply(z: np.ndarray, xs: np.ndarray, ys: np.ndarray, op: Op) -> None:
    """Draw ``op`` into ``z[iy, ix]`` (float64) sampled at (xs[ix], ys[iy]), in place."""
    xmin, xmax, ymin, ymax = op.shape.bbox()
    i0, i1 = np.searchsorted(xs, xmin, "left"), np.searchsorted(xs, xmax, "right")
    j0, j1 = np.searchsorted(ys, ymin, "left"), np.searchsorted(ys, ymax, "right")
    if i0 >= i1 or j0 >= j1:
        return
    x, y = xs[None, i0:i1], ys[j0:j1, None]
    inside = op.shape.contains(x, y)
    if not inside.any():
        return
    value = np.broadcast_to(op.profile(np.clip(op.shape.u_unit(x, y), 0.0, 1.0)), inside.shape)
    window = z[j0:j1, i0:i1]
    if op.mode == "set":
        window[inside] = value[inside]
    elif op.mode == "max":
        window[inside] = np.maximum(window[inside], value[inside])
    elif op.mode == "min":
        window[inside] = np.minimum(window[inside], value[inside])
    else:
        window[inside] += value[inside]


def evaluate(ops: Iterable[Op], xs: np.ndarray, ys: np.ndarray, *, base: float = 0.0) -> np.ndarray:
    """Heights of a layout on the grid xs × ys.

    Args:
        ops: Drawing operations, applied in order onto flat ground at ``base`` [m].
        xs: Sample x coordinates [m], shape (W,), sorted ascending.
        ys: Sample y coordinates [m], shape (H,), sorted ascending.
        base: Initial ground height [m].

    Returns:
        Heights [m], shape (H, W), float64, ``z[iy, ix]`` at (xs[ix], ys[iy]).
    """
    xs, ys = np.asarray(xs, np.float64), np.asarray(ys, np.float64)
    z = np.full((ys.size, xs.size), float(base))
    for op in ops:
        _apply(z, xs, ys, op)
    return z


def rasterise(
    ops: Iterable[Op], extent: tuple[float, float], resolution: float, *, base: float = 0.0
) -> np.ndarray:
    """Heights of a layout on the cell centres of the grid covering ``extent`` [m].

    Returns:
        Heights [m], shape (H, W) = (extent_y/r, extent_x/r), float64, ``h[iy, ix]``.
    """
    xs, ys = cell_centres(extent, resolution)
    return evaluate(ops, xs, ys, base=base)


def shapes_mask(shapes: Sequence[Shape], extent: tuple[float, float], resolution: float) -> np.ndarray:
    """Cells whose centre lies inside any of ``shapes``, shape (H, W), bool."""
    xs, ys = cell_centres(extent, resolution)
    mask = np.zeros((ys.size, xs.size))
    for s in shapes:
        _apply(mask, xs, ys, Op(shape=s, profile=Flat(z=1.0)))
    return mask > 0.5


# ------------------------------------------------------------------------------------------------
# Randomisation: height jitter and pit injection (§2)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class ValueNoise:
    """Smooth random height jitter: lattice values ~ U[−amplitude, amplitude], smoothstep-interpolated.

    Defined in metres (a lattice of pitch ``cell`` over the tile), so it is resolution
    independent: a grid samples the same continuous field at its cell centres.

    Attributes:
        values: Lattice values [m], shape (ny + 1, nx + 1), float64.
        cell: Lattice pitch [m].
    """

    values: np.ndarray
    cell: float

    def __call__(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Noise on the grid xs × ys [m] → shape (len(ys), len(xs)), float64 [m]."""
        ny, nx = self.values.shape
        fx = np.clip(np.asarray(xs, np.float64) / self.cell, 0, nx - 1 - 1e-9)
        fy = np.clip(np.asarray(ys, np.float64) / self.cell, 0, ny - 1 - 1e-9)
        ix, iy = np.floor(fx).astype(int), np.floor(fy).astype(int)
        tx, ty = fx - ix, fy - iy
        sx, sy = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)  # smoothstep: C¹ across lattice lines
        v = self.values
        top = v[iy[:, None], ix[None, :]] * (1 - sx) + v[iy[:, None], ix[None, :] + 1] * sx
        bot = v[iy[:, None] + 1, ix[None, :]] * (1 - sx) + v[iy[:, None] + 1, ix[None, :] + 1] * sx
        return top * (1 - sy)[:, None] + bot * sy[:, None]


def value_noise(
    rng: np.random.Generator, extent: tuple[float, float], *, amplitude: float, cell: float
) -> ValueNoise:
    """Draw a :class:`ValueNoise` field covering ``extent`` [m] (lattice pitch ``cell`` [m])."""
    if amplitude < 0 or cell <= 0:
        raise ValueError(f"value_noise needs amplitude ≥ 0 and cell > 0, got {amplitude}, {cell}")
    nx, ny = math.ceil(extent[0] / cell) + 1, math.ceil(extent[1] / cell) + 1
    return ValueNoise(values=rng.uniform(-amplitude, amplitude, size=(ny, nx)), cell=cell)


def obstacle_distance(
    blocked: np.ndarray, resolution: float, *, keep_out: Sequence[Shape] = ()
) -> np.ndarray:
    """Distance [m] from each cell centre to the nearest blocked cell, the border or a keep-out shape.

    The tile border counts as an obstacle (cells outside the tile are untraversable, §3).

    Args:
        blocked: Obstacle cells (e.g. ``leap.terrain.cost.untraversable``), shape (H, W), bool.
        resolution: Cell size [m].
        keep_out: Extra shapes treated as obstacles.

    Returns:
        Distance [m], shape (H, W), float64 (0 on obstacles).
    """
    h, w = blocked.shape
    if keep_out:
        blocked = blocked | shapes_mask(keep_out, (w * resolution, h * resolution), resolution)
    padded = np.pad(~blocked, 1, constant_values=False)  # outside the tile is untraversable
    return ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * resolution


@dataclass(frozen=True, kw_only=True)
class PitConfig:
    """Random pit injection (§2): how many pits, their size and depth, and their spacing."""

    count: tuple[int, int] = (2, 5)
    """Number of pits, drawn uniformly from [lo, hi]; fewer where the open ground runs out."""
    size: tuple[float, float] = (0.4, 1.0)
    """Pit diameter (disks) or side (squares) [m]."""
    depth: tuple[float, float] = (0.8, 1.5)
    """Pit depth below the local ground [m] (> Δh_max, so a pit is fatal)."""
    margin: float = 1.0
    """Free ground kept between a pit and any other obstacle, pit or the border [m]. Larger than
    the feasibility band of both (2 × (r + 0.15 m)), so the ring of free ground around every pit
    stays feasible and pits never disconnect the terrain."""


def inject_pits(
    rng: np.random.Generator,
    plan_heights: np.ndarray,
    blocked: np.ndarray,
    resolution: float,
    cfg: PitConfig,
    *,
    keep_out: Sequence[Shape] = (),
) -> list[Op]:
    """Place random pits on open ground, each isolated from every obstacle by ``cfg.margin``.

    Each pit's centre is drawn uniformly among the places where the distance from its footprint
    to the nearest obstacle (blocked cell, earlier pit, tile border or ``keep_out`` shape) is at
    least ``cfg.margin``, so adding pits never cuts a route (the ring around each pit is free).
    Decisions are taken on ``plan_heights`` — a fixed planning raster — so they do not depend
    on the resolution the tile is finally rasterised at.

    Args:
        rng: Random generator (consumed deterministically).
        plan_heights: Layout heights on the planning grid [m], shape (H, W), float64.
        blocked: Untraversable cells of the planning grid (§3), shape (H, W), bool.
        resolution: Cell size of the planning grid [m].
        cfg: Pit parameters.
        keep_out: Shapes pits must keep ``cfg.margin`` away from (spawn, goal, key features).

    Returns:
        The pit ops (absolute floor height below the ground sampled at the pit centre).
    """
    h, w = plan_heights.shape
    extent = (w * resolution, h * resolution)
    dist = obstacle_distance(blocked, resolution, keep_out=keep_out)
    ops: list[Op] = []
    for _ in range(int(rng.integers(cfg.count[0], cfg.count[1] + 1))):
        size = float(rng.uniform(*cfg.size))
        square = bool(rng.random() < 0.5)
        angle = float(rng.uniform(0, math.pi / 2))
        depth = float(rng.uniform(*cfg.depth))
        reach = size * (math.sqrt(0.5) if square else 0.5)  # circumradius
        # Centre cells where the footprint keeps the margin; the distance at a cell centre is
        # within r/√2 of the distance at any point of the cell, hence the extra r.
        iy_ok, ix_ok = np.nonzero(dist >= reach + cfg.margin + resolution)
        if ix_ok.size == 0:
            continue
        k = int(rng.integers(ix_ok.size))
        ix, iy = int(ix_ok[k]), int(iy_ok[k])
        cx, cy = (ix + float(rng.uniform())) * resolution, (iy + float(rng.uniform())) * resolution
        shape: Shape = (
            Rect(cx=cx, cy=cy, length=size, width=size, angle=angle)
            if square
            else Disk(cx=cx, cy=cy, radius=0.5 * size)
        )
        ops.append(pit(shape, float(plan_heights[iy, ix]) - depth))
        # Later pits keep their margin from this one too.
        footprint = shapes_mask([shape], extent, resolution)
        dist = np.minimum(dist, ndimage.distance_transform_edt(~footprint) * resolution)
    return ops
