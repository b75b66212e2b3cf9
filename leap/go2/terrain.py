"""Locomotion training terrains: pits, planks and steps as one heightmap of square patches (§13).

Built from the navigation tiles' own primitives (:mod:`leap.terrain.primitives`: ``box``,
``plank``, ``pit``, ``value_noise``, ``rasterise``), in metres, so the same layout can be sampled at
any resolution. The map is a grid of ``levels × len(KINDS)`` patches of side ``patch`` [m]: column
``k`` holds terrain kind ``KINDS[k]``, row ``l`` its difficulty ``l / (levels − 1)`` (IsaacLab's
terrain-generator layout: rows are the curriculum). Every patch is concentric around its centre, so
a robot spawned at the centre meets the feature whatever its heading:

- ``flat``: level ground with height jitter only.
- ``pits``: square rings of gaps (the robot must step over them), gap width 0.05 → 0.30 m.
- ``planks``: a centre platform in a pit 0.4 m deep, left along ±x and ±y by planks of width
  0.80 → 0.30 m (the Go2 trunk is 0.094 m wide, its stance ≈ 0.28 m).
- ``steps``: a pyramid of steps around the centre platform, step height 0.03 → 0.16 m, 0.30 m treads;
  odd rows climb (pyramid), even rows descend (inverted pyramid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from leap.go2.model import HeightField
from leap.terrain import primitives as P

KINDS: Final = ("flat", "pits", "planks", "steps")
"""Terrain kinds, one per patch column."""


@dataclass(frozen=True, kw_only=True)
class TerrainConfig:
    """Layout of the locomotion training map."""

    patch: float = 6.0
    """Side of one square patch [m]."""
    levels: int = 5
    """Difficulty rows (≥ 1)."""
    resolution: float = 0.05
    """Heightmap cell size [m] (must divide ``patch``)."""
    jitter: float = 0.015
    """Amplitude of the smooth height jitter [m] (the navigation tiles' ``value_noise``)."""
    seed: int = 0
    """Jitter seed."""

    def __post_init__(self) -> None:
        if self.levels < 1:
            raise ValueError(f"levels must be ≥ 1, got {self.levels}")
        if not self.patch >= 2.0:
            raise ValueError(f"patch must be ≥ 2 m, got {self.patch}")
        P.grid_shape((self.patch, self.patch), self.resolution)  # raises if r does not divide it
        if self.jitter < 0:
            raise ValueError(f"jitter must be ≥ 0 m, got {self.jitter}")


@dataclass(frozen=True, kw_only=True)
class LocoTerrain:
    """The rasterised map and where its patches are.

    Attributes:
        field: The heightmap placed with its corner at the world origin.
        config: The layout it was built from.
    """

    field: HeightField
    config: TerrainConfig

    def patch_centre(self, level: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """World xy [m] of patch centres, shape (..., 2), for integer ``level`` and ``kind`` arrays."""
        p = self.config.patch
        return np.stack([(np.asarray(kind) + 0.5) * p, (np.asarray(level) + 0.5) * p], axis=-1)


def _ring(cx: float, cy: float, outer: float, inner: float, z: float) -> list[P.Op]:
    """Square ring (outer side ``outer``, inner side ``inner``) of height z [m], as four boxes."""
    w = 0.5 * (outer - inner)
    off = 0.5 * (outer + inner) / 2
    return [
        P.box(cx, cy + off, outer, w, z),
        P.box(cx, cy - off, outer, w, z),
        P.box(cx + off, cy, w, inner, z),
        P.box(cx - off, cy, w, inner, z),
    ]


def patch_ops(
    kind: str, difficulty: float, cx: float, cy: float, patch: float, *, level: int = 0
) -> list[P.Op]:
    """Drawing ops of one patch centred at (cx, cy) [m] (see the module docstring for the kinds).

    Args:
        kind: One of :data:`KINDS`.
        difficulty: In [0, 1].
        cx, cy: Patch centre [m].
        patch: Patch side [m].
        level: Row index (selects climbing vs descending steps).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty must be in [0, 1], got {difficulty}")
    ops: list[P.Op] = []
    if kind == "pits":
        gap = 0.05 + 0.25 * difficulty
        sides = []
        side = 1.2
        while side + 2 * gap < patch - 0.4:
            sides.append(side)
            side += 2 * gap + 1.0
        for s in reversed(sides):
            ops += _ring(cx, cy, s + 2 * gap, s, -0.4)
    elif kind == "planks":
        width = 0.8 - 0.5 * difficulty
        plat = 1.0
        ops.append(P.pit(P.Rect(cx=cx, cy=cy, length=patch - 0.6, width=patch - 0.6), -0.4))
        ops.append(P.box(cx, cy, plat, plat, 0.0))
        reach = 0.5 * (patch - 0.6)
        for ang in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi):
            ops.append(
                P.plank(cx, cy, cx + reach * np.cos(ang), cy + reach * np.sin(ang), width, 0.0, overlap=0.1)
            )
    elif kind == "steps":
        rise = 0.03 + 0.13 * difficulty
        sign = 1.0 if level % 2 else -1.0
        tread = 0.3
        n = int((0.5 * patch - 0.5 - 0.6) / tread)
        # Concentric boxes from the outside in: the outer ring at height 0, centre at ±n·rise.
        for k in range(n + 1):
            side = 2 * (0.5 + (n - k) * tread) + 0.0
            ops.append(P.box(cx, cy, side, side, sign * k * rise))
    return ops


def make_terrain(config: TerrainConfig | None = None) -> LocoTerrain:
    """Rasterise the training map (deterministic in ``config.seed``).

    Returns:
        The map: (H, W) = (levels·patch/r, len(KINDS)·patch/r), corner at the world origin.
    """
    cfg = config or TerrainConfig()
    extent = (len(KINDS) * cfg.patch, cfg.levels * cfg.patch)
    ops: list[P.Op] = []
    for level in range(cfg.levels):
        difficulty = level / max(cfg.levels - 1, 1)
        for k, kind in enumerate(KINDS):
            ops += patch_ops(
                kind, difficulty, (k + 0.5) * cfg.patch, (level + 0.5) * cfg.patch, cfg.patch, level=level
            )
    h = P.rasterise(ops, extent, cfg.resolution)
    if cfg.jitter > 0:
        xs, ys = P.cell_centres(extent, cfg.resolution)
        h = h + P.value_noise(np.random.default_rng(cfg.seed), extent, amplitude=cfg.jitter, cell=0.5)(xs, ys)
    return LocoTerrain(field=HeightField(heights=h.astype(np.float32), resolution=cfg.resolution), config=cfg)


def single_patch(
    kind: str,
    difficulty: float,
    *,
    patch: float = 6.0,
    resolution: float = 0.05,
    jitter: float = 0.0,
    seed: int = 0,
    climb: bool = True,
) -> HeightField:
    """One patch of ``kind`` centred at the world origin (for evaluation).

    Args:
        climb: For ``steps``: the robot starts at the bottom and climbs outwards (else it descends).

    Returns:
        A heightmap of side ``patch`` [m] with its corner at (−patch/2, −patch/2).
    """
    ops = patch_ops(kind, difficulty, 0.5 * patch, 0.5 * patch, patch, level=0 if climb else 1)
    h = P.rasterise(ops, (patch, patch), resolution)
    if jitter > 0:
        xs, ys = P.cell_centres((patch, patch), resolution)
        h = h + P.value_noise(np.random.default_rng(seed), (patch, patch), amplitude=jitter, cell=0.5)(xs, ys)
    return HeightField(
        heights=h.astype(np.float32), resolution=resolution, origin=(-0.5 * patch, -0.5 * patch)
    )
