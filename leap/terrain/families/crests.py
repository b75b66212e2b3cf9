"""``crests``: a slope in three stages joined by two depressed bridges (§2).

Layout (canonical frame, uphill towards +x):

* the ground rises along x with gradient 0.04–0.08 and is cut into three stages by two fatal
  trenches across the whole tile (0.9–1.2 m wide, floor 1.2–1.8 m down), centred at
  x ≈ 5.4–6.0 m and 10.3–10.9 m; the spawn is at x ≈ 1.0–1.8 m;
* each trench is crossed by one bridge 0.60–0.70 m wide whose deck runs parallel to the slope
  0.25–0.30 m *below* the stage edges (a step down and a step up, both < Δh_max). A sight line
  from 0.4 m above the ground that grazes the near edge at distance L descends, relative to a
  deck parallel to the slope, by 0.4/L per metre whatever the grade, so the deck stays hidden
  while L > 0.4·w/drop (≤ 1.9 m for a trench w ≤ 1.2 m wide; from the spawn L ≥ 2.7 m);
* the bridges sit ≥ 1.6 m to the side of the straight line spawn → goal and ≥ 2.5 m apart in
  y, so the route zig-zags; 0–2 blocks (0.5–1.0 m high) stand on each stage as occluders.
"""

from __future__ import annotations

import numpy as np

from leap.terrain.families.base import (
    DECK_DROP,
    EXTENT,
    FATAL_FLOOR,
    Plan,
    disk_at,
    line_y_at,
    place_block,
    uniform,
)
from leap.terrain.primitives import Op, Rect, box, plank, ramp

HIDDEN_DECKS: tuple[str, ...] = ("bridges",)
HIDDEN_PITS: tuple[str, ...] = ()
LINE_BLOCKED = True
SUMMARY = "three uphill stages cut by fatal trenches, crossed only by two depressed bridges"


def plan(rng: np.random.Generator) -> Plan:
    """Lay out one ``crests`` instance (canonical frame)."""
    grade = uniform(rng, 0.04, 0.08)
    centres = [uniform(rng, 5.4, 6.0), uniform(rng, 10.3, 10.9)]
    widths = [uniform(rng, 0.9, 1.2), uniform(rng, 0.9, 1.2)]
    edges = [
        0.0,
        centres[0] - widths[0] / 2,
        centres[0] + widths[0] / 2,
        centres[1] - widths[1] / 2,
        centres[1] + widths[1] / 2,
        EXTENT[0],
    ]

    def ground(x: float, stage: int) -> float:
        del stage  # one plane: the stages differ only by where the trenches cut it
        return grade * x

    spawn = (uniform(rng, 1.0, 1.8), uniform(rng, 2.0, EXTENT[1] - 2.0))
    goal = (uniform(rng, 14.0, 14.8), uniform(rng, 2.0, EXTENT[1] - 2.0))

    ops: list[Op] = []
    for k in range(3):
        x0, x1 = edges[2 * k], edges[2 * k + 1]
        ops.append(
            ramp(
                0.5 * (x0 + x1),
                EXTENT[1] / 2,
                x1 - x0 + (0.2 if k in (0, 2) else 0.0),
                EXTENT[1] + 1.0,
                ground(x0, k),
                ground(x1, k),
            )
        )
    for k in range(2):
        ops.append(box(centres[k], EXTENT[1] / 2, widths[k], EXTENT[1] + 1.0, uniform(rng, *FATAL_FLOOR)))

    bridges: list[Rect] = []
    ys: list[float] = []
    for k in range(2):
        for _ in range(200):
            y = uniform(rng, 1.2, EXTENT[1] - 1.2)
            if abs(y - line_y_at(spawn, goal, centres[k])) >= 1.6 and all(abs(y - b) >= 2.5 for b in ys):
                break
        ys.append(y)
        drop = uniform(rng, *DECK_DROP)
        xa, xb = edges[2 * k + 1], edges[2 * k + 2]
        op = plank(
            xa - 0.05,
            y,
            xb + 0.05,
            y,
            uniform(rng, 0.60, 0.70),
            (ground(xa - 0.05, k) - drop, ground(xb + 0.05, k + 1) - drop),
        )
        ops.append(op)
        bridges.append(op.shape)  # type: ignore[arg-type]

    # Occluding blocks on the stages, clear of the spawn, the goal and the bridge landings.
    placed = [(*spawn, 1.0), (*goal, 1.0)]
    for k, y in enumerate(ys):
        placed += [(edges[2 * k + 1] - 0.5, y, 1.2), (edges[2 * k + 2] + 0.5, y, 1.2)]
    blocks: list[Rect] = []
    for k in range(3):
        x0, x1 = edges[2 * k] + 0.8, edges[2 * k + 1] - 0.8
        for _ in range(int(rng.integers(0, 3))):
            rect = place_block(rng, (x0, x1), 1.4, placed)
            if rect is not None:
                blocks.append(rect)
                ops.append(
                    box(
                        rect.cx,
                        rect.cy,
                        rect.length,
                        rect.width,
                        ground(rect.cx, k) + uniform(rng, 0.5, 1.0),
                        angle=rect.angle,
                    )
                )

    landings = [disk_at((edges[2 * k + 1] - 0.3, y), 1.0) for k, y in enumerate(ys)]
    landings += [disk_at((edges[2 * k + 2] + 0.3, y), 1.0) for k, y in enumerate(ys)]
    return Plan(
        ops=ops,
        spawn=spawn,
        goal=goal,
        features={
            "bridges": bridges,
            "trenches": [
                Rect(cx=c, cy=EXTENT[1] / 2, length=w, width=EXTENT[1])
                for c, w in zip(centres, widths, strict=True)
            ],
            "blocks": blocks,
        },
        notes={"grade": grade},
        keep_out=landings,
    )
