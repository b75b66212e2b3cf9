"""``pillars``: a dense field of pillars with traversable and dead-end alleys (§2).

Layout (canonical frame): open ground on both ends; across the middle (x ≈ 3–13 m, the whole
height of the tile) a maze on a square lattice of pitch 1.3–1.5 m:

* a pillar (0.45–0.55 m square, 0.6–1.6 m high: above the 0.4 m camera) stands on every lattice
  node, so open lattice edges are alleys ~0.9 m wide (passable: the body needs 0.3 m plus the
  0.15 m dilation on each side);
* a closed edge gets an extra pillar between its two nodes, leaving ≤ 0.1 m slits (impassable);
* which edges are open is a random spanning tree of the lattice cells (randomised depth-first
  search: every cell reachable, many dead ends) plus ~12 % of the remaining walls removed for
  loops; 1–2 entrances on the spawn side and 1–2 exits on the goal side. The crossing is a
  search problem; the pillars rise into a level view, so nothing here is hidden by design.
"""

from __future__ import annotations

import numpy as np

from leap.terrain.families.base import EXTENT, Plan, uniform
from leap.terrain.primitives import Flat, Op, Rect, box, pillar

HIDDEN_DECKS: tuple[str, ...] = ()
HIDDEN_PITS: tuple[str, ...] = ()
LINE_BLOCKED = False
SUMMARY = "a maze of dense pillars: alleys between pillars, dead ends, 1–2 entrances and exits"

_SLIT = 0.08
"""Gap between a wall pillar and its node pillars [m]: far below the passable width."""


def _maze(rng: np.random.Generator, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Open walls of a maze on nx × ny cells: randomised DFS spanning tree, then extra openings.

    Returns:
        ``open_v`` (nx − 1, ny): the wall between cells (i, j) and (i + 1, j) is open;
        ``open_h`` (nx, ny − 1): the wall between cells (i, j) and (i, j + 1) is open.
    """
    open_v = np.zeros((nx - 1, ny), bool)
    open_h = np.zeros((nx, ny - 1), bool)
    seen = np.zeros((nx, ny), bool)
    start = (int(rng.integers(nx)), int(rng.integers(ny)))
    stack = [start]
    seen[start] = True
    while stack:
        i, j = stack[-1]
        nbrs = [
            (a, b)
            for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
            if 0 <= a < nx and 0 <= b < ny and not seen[a, b]
        ]
        if not nbrs:
            stack.pop()
            continue
        a, b = nbrs[int(rng.integers(len(nbrs)))]
        if a != i:
            open_v[min(a, i), j] = True
        else:
            open_h[i, min(b, j)] = True
        seen[a, b] = True
        stack.append((a, b))
    walls = [("v", i, j) for i in range(nx - 1) for j in range(ny) if not open_v[i, j]]
    walls += [("h", i, j) for i in range(nx) for j in range(ny - 1) if not open_h[i, j]]
    for k in rng.permutation(len(walls))[: round(0.12 * len(walls))]:
        kind, i, j = walls[int(k)]
        (open_v if kind == "v" else open_h)[i, j] = True
    return open_v, open_h


def plan(rng: np.random.Generator) -> Plan:
    """Lay out one ``pillars`` instance (canonical frame)."""
    pitch = uniform(rng, 1.3, 1.5)
    size = uniform(rng, 0.45, 0.55)
    x0 = uniform(rng, 2.8, 3.4)
    nx = int((13.2 - x0) // pitch)
    ny = int((EXTENT[1] - 0.6) // pitch)
    y0 = 0.5 * (EXTENT[1] - ny * pitch)
    x1 = x0 + nx * pitch
    open_v, open_h = _maze(rng, nx, ny)
    entrances = sorted(int(j) for j in rng.choice(ny, size=int(rng.integers(1, 3)), replace=False))
    exits = sorted(int(j) for j in rng.choice(ny, size=int(rng.integers(1, 3)), replace=False))

    ops: list[Op] = []
    for i in range(nx + 1):
        for j in range(ny + 1):
            ops.append(
                pillar(
                    x0 + i * pitch + uniform(rng, -0.03, 0.03),
                    y0 + j * pitch + uniform(rng, -0.03, 0.03),
                    size * uniform(rng, 0.95, 1.05),
                    uniform(rng, 0.6, 1.6),
                )
            )
    wall_len = pitch - size - 2 * _SLIT

    def wall(cx: float, cy: float, along_y: bool) -> None:
        w = size * uniform(rng, 0.8, 1.0)
        length, width = (w, wall_len) if along_y else (wall_len, w)
        ops.append(
            Op(
                shape=Rect(cx=cx, cy=cy, length=length, width=width),
                profile=Flat(z=uniform(rng, 0.6, 1.6)),
                mode="max",
            )
        )

    # Vertical walls (between horizontally adjacent cells), incl. the left/right boundaries.
    for i in range(nx + 1):
        for j in range(ny):
            if i == 0:
                closed = j not in entrances
            elif i == nx:
                closed = j not in exits
            else:
                closed = not open_v[i - 1, j]
            if closed:
                wall(x0 + i * pitch, y0 + (j + 0.5) * pitch, along_y=True)
    # Horizontal walls, incl. the bottom/top boundaries (always closed).
    for i in range(nx):
        for j in range(ny + 1):
            if j in (0, ny) or not open_h[i, j - 1]:
                wall(x0 + (i + 0.5) * pitch, y0 + j * pitch, along_y=False)
    # Seal the strips between the outer pillar rows and the tile border.
    for yc, yw in ((0.5 * y0, y0 + 0.1), (EXTENT[1] - 0.5 * y0, y0 + 0.1)):
        ops.append(box(0.5 * (x0 + x1), yc, x1 - x0 + size, yw, uniform(rng, 0.6, 1.0), mode="max"))

    # Dead ends: cells with exactly one open side.
    degree = np.zeros((nx, ny), int)
    degree[:-1] += open_v
    degree[1:] += open_v
    degree[:, :-1] += open_h
    degree[:, 1:] += open_h
    degree[0, entrances] += 1
    degree[-1, exits] += 1

    def cell(i: int, j: int) -> Rect:
        return Rect(
            cx=x0 + (i + 0.5) * pitch, cy=y0 + (j + 0.5) * pitch, length=pitch - size, width=pitch - size
        )

    spawn = (uniform(rng, 0.9, x0 - 1.3), uniform(rng, 2.5, EXTENT[1] - 2.5))
    goal = (uniform(rng, x1 + 1.3, EXTENT[0] - 0.9), uniform(rng, 2.5, EXTENT[1] - 2.5))
    return Plan(
        ops=ops,
        spawn=spawn,
        goal=goal,
        features={
            "entrances": [
                Rect(cx=x0, cy=y0 + (j + 0.5) * pitch, length=size, width=pitch - size) for j in entrances
            ],
            "exits": [Rect(cx=x1, cy=y0 + (j + 0.5) * pitch, length=size, width=pitch - size) for j in exits],
            "dead_ends": [cell(i, j) for i in range(nx) for j in range(ny) if degree[i, j] == 1],
            "field": Rect(cx=0.5 * (x0 + x1), cy=EXTENT[1] / 2, length=x1 - x0 + size, width=EXTENT[1]),
        },
        notes={"pitch": pitch, "cells": [nx, ny], "dead_ends": int((degree == 1).sum())},
        keep_out=[Rect(cx=0.5 * (x0 + x1), cy=EXTENT[1] / 2, length=x1 - x0 + size + 0.2, width=EXTENT[1])],
    )
