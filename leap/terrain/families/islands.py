"""``islands``: moat-ringed level platforms around spawn and goal, elevated platforms between (§2).

Layout (canonical frame, spawn on the low-x side; paper Fig. 3):

* the spawn and the goal each stand on a level disk platform (radius 1.4–1.7 m) ringed by a
  fatal moat (0.9–1.1 m wide, floor 1.2–1.8 m down);
* each moat is crossed only by narrow planks 0.60–0.70 m wide (the body is 0.3 m; the feasible
  core that survives the 0.15 m dilation is ~0.25 m wide at r = 0.025 m), depressed 0.25–0.30 m
  below the ground, so they lie below a level gaze;
* crossings run along the grid axes (± 8°), landing ≥ 1 m inside the tile; the spawn moat has
  1–2 of them at least 65° off the direction to the goal (to the side or behind: never in the
  level field of view, ±43.5°), the goal moat 1–2 at least 40° off the direction to the spawn,
  so the straight line spawn → goal crosses both moats;
* between the rings, 2–4 elevated platforms (0.5–0.9 m high, too high to step on), half of
  them with an access ramp (slope ≈ 0.35).
"""

from __future__ import annotations

import math

import numpy as np

from leap.terrain.families.base import (
    DECK_DROP,
    EXTENT,
    FATAL_FLOOR,
    Plan,
    clear_of,
    disk_at,
    rect_radius,
    uniform,
)
from leap.terrain.primitives import Disk, Op, Rect, box, moat, plank, ramp

HIDDEN_DECKS: tuple[str, ...] = ("spawn_crossings",)
HIDDEN_PITS: tuple[str, ...] = ()
LINE_BLOCKED = True
SUMMARY = "spawn and goal platforms ringed by fatal moats, crossed only by narrow depressed planks"

_PLANK_WIDTH = (0.60, 0.70)
_LANDING = 0.7
"""A crossing's landing point lies this far beyond the moat [m] and ≥ 1 m inside the tile, so it
opens onto the field rather than onto a pocket between the ring and the tile border."""


def _ring(
    rng: np.random.Generator,
    centre: tuple[float, float],
    inner: float,
    width: float,
    floor: float,
    away: float,
    min_off: float,
    count: int,
) -> tuple[list[Op], list[Rect]]:
    """A moat ring with up to ``count`` crossings at least ``min_off`` [rad] off direction ``away``.

    Crossings run along the grid axes (± 8°): a plank of 0.60–0.70 m keeps a feasible core even
    at r = 0.1 m only when it is close to axis-aligned (a diagonal one loses ~√2 × more to the
    3 × 3 stencil and the dilation).
    """
    ops: list[Op] = [moat(centre[0], centre[1], inner, width, floor)]
    reach = inner + width + _LANDING
    options = []
    for k in range(4):
        a = k * math.pi / 2 + math.radians(uniform(rng, -8.0, 8.0))
        ex, ey = centre[0] + reach * math.cos(a), centre[1] + reach * math.sin(a)
        if (
            abs(math.remainder(a - away, 2 * math.pi)) >= min_off
            and 1.0 < ex < EXTENT[0] - 1.0
            and 1.0 < ey < EXTENT[1] - 1.0
        ):
            options.append(a)
    angles = [options[int(i)] for i in rng.permutation(len(options))[:count]]
    planks: list[Rect] = []
    for a in angles:
        c, s = math.cos(a), math.sin(a)
        r0, r1 = inner - 0.05, inner + width + 0.05
        op = plank(
            centre[0] + r0 * c,
            centre[1] + r0 * s,
            centre[0] + r1 * c,
            centre[1] + r1 * s,
            uniform(rng, *_PLANK_WIDTH),
            -uniform(rng, *DECK_DROP),
        )
        ops.append(op)
        planks.append(op.shape)  # type: ignore[arg-type]
    return ops, planks


def plan(rng: np.random.Generator) -> Plan:
    """Lay out one ``islands`` instance (canonical frame)."""
    rs, ws = uniform(rng, 1.4, 1.7), uniform(rng, 0.9, 1.1)
    rg, wg = uniform(rng, 1.4, 1.7), uniform(rng, 0.9, 1.1)
    sx = rs + ws + uniform(rng, 0.3, 0.6)
    gx = EXTENT[0] - (rg + wg + uniform(rng, 0.3, 0.6))
    sy = uniform(rng, rs + ws + 0.3, EXTENT[1] - rs - ws - 0.3)
    gy = uniform(rng, rg + wg + 0.3, EXTENT[1] - rg - wg - 0.3)
    to_goal = math.atan2(gy - sy, gx - sx)

    ops_s, planks_s = _ring(
        rng, (sx, sy), rs, ws, uniform(rng, *FATAL_FLOOR), to_goal, math.radians(65), int(rng.integers(1, 3))
    )
    ops_g, planks_g = _ring(
        rng,
        (gx, gy),
        rg,
        wg,
        uniform(rng, *FATAL_FLOOR),
        to_goal + math.pi,
        math.radians(40),
        int(rng.integers(1, 3)),
    )
    ops: list[Op] = []

    # Elevated platforms between the rings, clear of both rings and of each other. They are drawn
    # first, so the moats (drawn after) cut any ramp that reaches a ring.
    placed = [(sx, sy, rs + ws), (gx, gy, rg + wg)]
    platforms: list[Rect] = []
    target = int(rng.integers(2, 5))
    for _ in range(60):
        if len(platforms) == target:
            break
        rect = Rect(
            cx=uniform(rng, 4.0, EXTENT[0] - 4.0),
            cy=uniform(rng, 1.2, EXTENT[1] - 1.2),
            length=uniform(rng, 1.0, 2.4),
            width=uniform(rng, 0.8, 1.8),
            angle=uniform(rng, 0, math.pi),
        )
        z = uniform(rng, 0.5, 0.9)
        run = z / 0.35 if rng.random() < 0.5 else 0.0  # an access ramp of slope ≈ 0.35, or none
        radius = rect_radius(rect) + run
        if not clear_of((rect.cx, rect.cy), radius, placed, gap=1.2):
            continue
        placed.append((rect.cx, rect.cy, radius))
        platforms.append(rect)
        ops.append(box(rect.cx, rect.cy, rect.length, rect.width, z, angle=rect.angle))
        if run:  # against one long side, rising from the ground to the platform top
            side = rng.choice([-1.0, 1.0])
            nx, ny = -math.sin(rect.angle) * side, math.cos(rect.angle) * side  # outward normal
            d = 0.5 * rect.width + 0.5 * run
            ops.append(
                ramp(
                    rect.cx + d * nx,
                    rect.cy + d * ny,
                    run,
                    min(0.9, rect.length),
                    z,
                    0.0,
                    angle=math.atan2(ny, nx),
                )
            )
    ops += ops_s + ops_g

    return Plan(
        ops=ops,
        spawn=(sx, sy),
        goal=(gx, gy),
        features={
            "spawn_crossings": planks_s,
            "goal_crossings": planks_g,
            "spawn_moat": Disk(cx=sx, cy=sy, radius=rs + ws, inner=rs),
            "goal_moat": Disk(cx=gx, cy=gy, radius=rg + wg, inner=rg),
            "platforms": platforms,
        },
        notes={"spawn_crossings": len(planks_s), "goal_crossings": len(planks_g)},
        keep_out=[disk_at((sx, sy), rs + ws + 0.5), disk_at((gx, gy), rg + wg + 0.5)],
    )
