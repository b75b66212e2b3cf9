"""What every family planner returns (a :class:`Plan`) and the placement helpers they share (§2).

A planner is a pure function of a ``numpy.random.Generator``: it lays the terrain out in world
metres — never in cells — so the layout is independent of the resolution it is rasterised at.
The layout frame is canonical (spawn on the low-x side, goal on the high-x side); the driver in
:mod:`leap.terrain.families` mirrors it at random, injects pits and adds the height jitter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from leap import constants as C
from leap.terrain.primitives import Disk, Op, Rect, Shape

EXTENT: tuple[float, float] = (C.TILE_SIZE_X, C.TILE_SIZE_Y)
"""Tile extent (x, y) [m] (§1)."""

DECK_DROP: tuple[float, float] = (0.25, 0.30)
"""Depth of a depressed crossing below the ground it connects [m]. Below the camera's level
gaze, but a step < Δh_max = 0.4 m even with the height jitter and the 3 × 3 feasibility stencil
at r = 0.1 m (0.30 + 0.05 jitter + slope ≤ 0.36 m)."""

FATAL_FLOOR: tuple[float, float] = (-1.8, -1.2)
"""Floor height of moats, trenches, chasms and bridge pits [m]: far deeper than Δh_max, so a
drop is fatal and a level gaze from 0.4 m never reaches the floor of a gap a metre away."""


@dataclass(kw_only=True)
class Plan:
    """A family's layout in world metres, before mirroring, pits and jitter.

    Attributes:
        ops: Drawing operations onto flat ground at height 0, applied in order.
        spawn: Nominal spawn x0* (x, y) [m].
        goal: Goal (x, y) on the ground [m].
        features: Decisive features: name → shape or list of shapes.
        notes: JSON-compatible scalars about the instance (e.g. which bridge is the decoy).
        keep_out: Shapes random pits must keep their margin away from (crossings, landings).
    """

    ops: list[Op]
    spawn: tuple[float, float]
    goal: tuple[float, float]
    features: dict[str, Shape | list[Shape]] = field(default_factory=dict)
    notes: dict[str, Any] = field(default_factory=dict)
    keep_out: list[Shape] = field(default_factory=list)

    def flipped(self, flip_x: bool, flip_y: bool) -> Plan:
        """The same layout mirrored about x = 8 m and/or y = 5 m."""
        if not (flip_x or flip_y):
            return self

        def pt(p: tuple[float, float]) -> tuple[float, float]:
            return (EXTENT[0] - p[0] if flip_x else p[0], EXTENT[1] - p[1] if flip_y else p[1])

        def sh(s: Shape | list[Shape]) -> Shape | list[Shape]:
            return (
                [x.flipped(EXTENT, flip_x, flip_y) for x in s]
                if isinstance(s, list)
                else s.flipped(EXTENT, flip_x, flip_y)
            )

        return replace(
            self,
            ops=[op.flipped(EXTENT, flip_x, flip_y) for op in self.ops],
            spawn=pt(self.spawn),
            goal=pt(self.goal),
            features={k: sh(v) for k, v in self.features.items()},
            keep_out=[s.flipped(EXTENT, flip_x, flip_y) for s in self.keep_out],
        )


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """One draw from U[lo, hi) as a Python float."""
    return float(rng.uniform(lo, hi))


def clear_of(
    shape_centre: tuple[float, float], radius: float, placed: list[tuple[float, float, float]], gap: float
) -> bool:
    """True when a disk (centre, radius) keeps ``gap`` [m] from every placed (x, y, radius) disk."""
    x, y = shape_centre
    return all(math.hypot(x - px, y - py) >= radius + pr + gap for px, py, pr in placed)


def rect_radius(rect: Rect) -> float:
    """Circumradius of a rectangle [m]."""
    return 0.5 * math.hypot(rect.length, rect.width)


def place_block(
    rng: np.random.Generator,
    x_range: tuple[float, float],
    max_size: float,
    placed: list[tuple[float, float, float]],
    *,
    gap: float = 0.9,
    tries: int = 30,
) -> Rect | None:
    """A randomly placed, rotated rectangle clear of every ``placed`` disk, or None after ``tries``.

    Draws centre x ∈ x_range, y ∈ [1, 9] m, side lengths in [0.5, max_size] m and an angle in
    [0, π), in that order per try; an accepted block is appended to ``placed``.
    """
    for _ in range(tries):
        rect = Rect(
            cx=uniform(rng, *x_range),
            cy=uniform(rng, 1.0, EXTENT[1] - 1.0),
            length=uniform(rng, 0.5, max_size),
            width=uniform(rng, 0.5, max_size),
            angle=uniform(rng, 0, math.pi),
        )
        if clear_of((rect.cx, rect.cy), rect_radius(rect), placed, gap=gap):
            placed.append((rect.cx, rect.cy, rect_radius(rect)))
            return rect
    return None


def disk_at(xy: tuple[float, float], radius: float) -> Disk:
    return Disk(cx=xy[0], cy=xy[1], radius=radius)


def line_y_at(p0: tuple[float, float], p1: tuple[float, float], x: float) -> float:
    """y of the straight line p0 → p1 at abscissa x (p0, p1 with distinct x)."""
    t = (x - p0[0]) / (p1[0] - p0[0])
    return p0[1] + t * (p1[1] - p0[1])
