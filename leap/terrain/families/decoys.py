"""``decoys``: a centre platform flanked by two outer platforms over chasms, three bridges a side (§2).

Layout (canonical frame):

* the spawn stands on the centre platform (x ≈ 5.4–6.0 … 10.0–10.6 m), flanked on both sides by
  fatal chasms 1.2–1.5 m wide across the whole tile, beyond which lie the outer platforms;
* each chasm is crossed by three short bridges (0.60–0.75 m wide, decks 0.27–0.32 m below the
  platforms, so the platform edge hides them from afar and from the side) at y ≈ 1.3–2.3,
  4.3–5.7 and 7.7–8.7 m; exactly one per side is clear, the other two are cut by a pit
  0.45–0.55 m long at 30–50 % of the span;
* the spawn keeps ≥ 2 m from both chasms. A sight line from 0.4 m grazing the platform edge at
  distance L sinks 0.4/L per metre, so it reaches a deck 0.27 m down only ≥ 0.68·L past the edge
  — beyond the far end of the pit (≤ 1 m past the edge for L ≥ 1.7 m): no ray from the spawn
  looks into a pit;
* the goal is on one of the outer platforms (the side is randomised, and the whole layout is
  mirrored at random as well), placed so that the straight line spawn → goal stays ≥ 0.8 m
  off the clear bridge.
"""

from __future__ import annotations

import numpy as np

from leap.terrain.families.base import EXTENT, FATAL_FLOOR, Plan, disk_at, line_y_at, uniform
from leap.terrain.primitives import Op, Rect, box, pit, plank

HIDDEN_DECKS: tuple[str, ...] = ()
HIDDEN_PITS = ("decoy_pits",)
LINE_BLOCKED = True
SUMMARY = "spawn on a centre platform; each side three short bridges, exactly one clear"


def plan(rng: np.random.Generator) -> Plan:
    """Lay out one ``decoys`` instance (canonical frame)."""
    c0, c1 = uniform(rng, 5.4, 6.0), uniform(rng, 10.0, 10.6)
    w0, w1 = uniform(rng, 1.2, 1.4), uniform(rng, 1.2, 1.4)
    chasms = [(c0 - w0, c0), (c1, c1 + w1)]  # (x start, x end) of the left and right chasms
    ops: list[Op] = [
        box(0.5 * (a + b), EXTENT[1] / 2, b - a, EXTENT[1] + 1.0, uniform(rng, *FATAL_FLOOR))
        for a, b in chasms
    ]

    spans: list[list[Rect]] = []
    pits: list[Rect] = []
    clear: list[int] = []
    for a, b in chasms:
        side: list[Rect] = []
        ok = int(rng.integers(3))
        clear.append(ok)
        floor = uniform(rng, *FATAL_FLOOR)
        for k, (lo, hi) in enumerate(((1.3, 2.3), (4.3, 5.7), (7.7, 8.7))):
            y, width = uniform(rng, lo, hi), uniform(rng, 0.60, 0.75)
            op = plank(a, y, b, y, width, -uniform(rng, 0.27, 0.32), overlap=0.05)
            ops.append(op)
            side.append(op.shape)  # type: ignore[arg-type]
            if k != ok:
                near = b if b <= c0 else a  # the end next to the centre platform
                frac = uniform(rng, 0.3, 0.5)
                rect = Rect(
                    cx=near + frac * (a + b - 2 * near),
                    cy=y,
                    length=uniform(rng, 0.45, 0.55),
                    width=width + 0.2,
                )
                pits.append(rect)
                ops.append(pit(rect, floor))
        spans.append(side)

    goal_side = int(rng.integers(2))  # 0: low-x platform, 1: high-x platform
    spawn = (uniform(rng, c0 + 2.0, c1 - 2.0), uniform(rng, 4.0, 6.0))
    a, b = chasms[goal_side]
    good = spans[goal_side][clear[goal_side]]
    for _ in range(200):
        gx = uniform(rng, 1.2, a - 1.2) if goal_side == 0 else uniform(rng, b + 1.2, EXTENT[0] - 1.2)
        goal = (gx, uniform(rng, 1.5, EXTENT[1] - 1.5))
        ys = [line_y_at(spawn, goal, x) for x in (a, b)]
        if min(abs(y - good.cy) for y in ys) >= 0.5 * good.width + 0.8:
            break

    return Plan(
        ops=ops,
        spawn=spawn,
        goal=goal,
        features={
            "decoy_pits": pits,
            "bridges": spans[0] + spans[1],
            "clear_bridges": [spans[0][clear[0]], spans[1][clear[1]]],
            "goal_side_bridges": spans[goal_side],
            "chasms": [
                Rect(cx=0.5 * (a + b), cy=EXTENT[1] / 2, length=b - a, width=EXTENT[1]) for a, b in chasms
            ],
        },
        notes={"clear_slot_per_side": clear},
        keep_out=[
            disk_at((x, s.cy), 0.9)
            for (a, b), side in zip(chasms, spans, strict=True)
            for s in side
            for x in (a - 0.3, b + 0.3)
        ],
    )
