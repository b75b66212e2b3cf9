"""``bridges``: two decks joined by two bridges, one traversable, one a decoy with a pit (§2).

Layout (canonical frame; paper Fig. 1):

* deck A (spawn) and deck B (goal) at ground level, separated by a fatal chasm across the whole
  tile, 3–4 m long, starting at x ≈ 6–7 m;
* two arched bridges (deck 0.70–0.85 m wide between railings 0.1 m wide and 0.45–0.6 m high,
  crest 0.30–0.50 m above the decks) span the chasm, one in each outer third of the tile
  (y ≈ 1.3–3.0 m and 7.0–8.7 m), so the straight line spawn → goal (spawn and goal at
  y ≈ 4–6 m) runs into the chasm;
* on the decoy bridge (either one, at random) a pit 0.6–0.9 m long cuts the deck on the far side
  of the crest (60–80 % of the span): the crest hides it end-on (the deck beyond the crest falls
  away faster than a sight line from 0.4 m), the railings from the side, so from the spawn no
  ray looks into it — it stays occluded until the agent is near;
* 1–2 blocks (0.5–1.0 m high) stand on each deck.
"""

from __future__ import annotations

import numpy as np

from leap.terrain.families.base import (
    EXTENT,
    FATAL_FLOOR,
    Plan,
    disk_at,
    place_block,
    uniform,
)
from leap.terrain.primitives import Arch, Op, Rect, box, pit, plank

HIDDEN_DECKS: tuple[str, ...] = ()
HIDDEN_PITS: tuple[str, ...] = ("decoy_pit",)
LINE_BLOCKED = True
SUMMARY = "two decks over a chasm, two arched bridges: one clear, one a decoy with an occluded pit"

_RAIL = 0.1
"""Railing width [m]."""
_RAIL_HEIGHT = (0.45, 0.6)
"""Railing top above the deck [m]: a wall (> Δh_max) at least as high as the camera, so no ray
from the side looks into the decoy's pit."""


def plan(rng: np.random.Generator) -> Plan:
    """Lay out one ``bridges`` instance (canonical frame)."""
    xa = uniform(rng, 6.0, 7.0)
    xb = xa + uniform(rng, 3.0, 4.0)
    floor = uniform(rng, *FATAL_FLOOR)
    ops: list[Op] = [box(0.5 * (xa + xb), EXTENT[1] / 2, xb - xa, EXTENT[1] + 1.0, floor)]

    spawn = (uniform(rng, 1.5, xa - 2.5), uniform(rng, 4.0, 6.0))
    goal = (uniform(rng, xb + 2.5, 14.5), uniform(rng, 4.0, 6.0))

    decoy = int(rng.integers(2))
    spans: list[Rect] = []
    pit_rect = None
    for k, y in enumerate((uniform(rng, 1.3, 3.0), uniform(rng, 7.0, 8.7))):
        inner = uniform(rng, 0.70, 0.85)
        width = inner + 2 * _RAIL
        rise = uniform(rng, 0.30, 0.50)
        op = plank(xa, y, xb, y, width, 0.0, rise=rise, overlap=0.1)
        ops.append(op)
        spans.append(op.shape)  # type: ignore[arg-type]
        rail_h = uniform(rng, *_RAIL_HEIGHT)
        for side in (-1.0, 1.0):  # railings over the chasm only, following the arch
            yr = y + side * 0.5 * (inner + _RAIL)
            ops.append(
                Op(
                    shape=Rect(cx=0.5 * (xa + xb), cy=yr, length=xb - xa, width=_RAIL),
                    profile=Arch(z_end=rail_h, rise=rise),
                )
            )
        if k == decoy:
            length = uniform(rng, 0.6, 0.9)
            cx = xa + uniform(rng, 0.6, 0.8) * (xb - xa)
            pit_rect = Rect(cx=cx, cy=y, length=length, width=inner)
            ops.append(pit(pit_rect, floor))
    assert pit_rect is not None

    # Blocks on the decks, clear of spawn, goal, the line between them near the chasm, landings.
    placed = [(*spawn, 1.2), (*goal, 1.2)]
    for s in spans:
        placed += [(xa - 0.6, s.cy, 1.2), (xb + 0.6, s.cy, 1.2)]
    blocks: list[Rect] = []
    for lo, hi in ((0.8, xa - 0.8), (xb + 0.8, EXTENT[0] - 0.8)):
        for _ in range(int(rng.integers(1, 3))):
            rect = place_block(rng, (lo, hi), 1.5, placed)
            if rect is not None:
                blocks.append(rect)
                ops.append(
                    box(rect.cx, rect.cy, rect.length, rect.width, uniform(rng, 0.5, 1.0), angle=rect.angle)
                )

    return Plan(
        ops=ops,
        spawn=spawn,
        goal=goal,
        features={
            "decoy_pit": pit_rect,
            "decoy_bridge": spans[decoy],
            "clear_bridge": spans[1 - decoy],
            "chasm": Rect(cx=0.5 * (xa + xb), cy=EXTENT[1] / 2, length=xb - xa, width=EXTENT[1]),
            "blocks": blocks,
        },
        notes={"decoy_is_upper_in_canonical_frame": bool(decoy)},
        keep_out=[disk_at((x, s.cy), 1.0) for s in spans for x in (xa - 0.3, xb + 0.3)],
    )
