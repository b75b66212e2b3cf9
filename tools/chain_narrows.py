"""Where along the waypoint chain are the narrow crossings? The spans of spawn distance d over which
a tile's chain runs through a corridor narrower than a clearance, per layout.

    python tools/chain_narrows.py --families islands crests --layouts 8 [--clearance 0.2] [--json out.json]

A chain point is *narrow* when its cell centre lies within ``--clearance`` [m] of the nearest
infeasible cell centre (the exact Euclidean distance transform of the §3 feasible mask, whose
dilation by the body radius is already in it): on the 0.60–0.70 m planks of ``islands`` and
``crests`` the feasible core is ≈ 0.25 m wide, so its points are ≤ 0.125 m from the edge. d is
the §5 spawn distance, the chain's arc-length fraction measured from the goal, so a span (lo, hi)
says that spawns at d between lo and hi start on the crossing, and spawns beyond hi have to find
and enter it. Tiles are the held-out layouts at the paper's 0.025 m (cached; ``--resolution`` and
``--seed-offset`` for others). docs/training.md ("Where the curricula stop").
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy.ndimage import distance_transform_edt

from leap import constants as C
from leap.terrain.cache import load_or_solve_many
from leap.terrain.tile import SolvedTile


def spawn_distance(solved: SolvedTile) -> np.ndarray:
    """The §5 spawn distance d of every chain point (1 at x0*, 0 at the goal), float64."""
    arc = solved.chain.arclength.astype(np.float64)
    return (arc[-1] - arc) / arc[-1]


def narrow_spans(solved: SolvedTile, clearance: float, min_span: float = 0.01) -> list[tuple[float, float]]:
    """The spans (d_lo, d_hi) of spawn distance, goal side first, over which the chain's points lie
    within ``clearance`` [m] of an infeasible cell centre; spans shorter than ``min_span`` are left
    out (a chain grazing a corner)."""
    if not clearance > 0:
        raise ValueError(f"clearance must be > 0 m, got {clearance}")
    if solved.chain.length <= 0:
        return []
    dist = distance_transform_edt(solved.feasible) * solved.tile.resolution
    d = spawn_distance(solved)
    ix, iy = solved.tile.cell_of(solved.chain.points)
    narrow = dist[iy, ix] < clearance
    spans: list[tuple[float, float]] = []
    k = 0
    while k < len(d):
        if not narrow[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(d) and narrow[j + 1]:
            j += 1
        lo, hi = float(d[j]), float(d[k])  # d falls along the chain (index 0 is the spawn x0*)
        if hi - lo >= min_span:
            spans.append((lo, hi))
        k = j + 1
    return sorted(spans)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--families", nargs="+", default=list(C.FAMILIES), choices=C.FAMILIES)
    p.add_argument("--layouts", type=int, default=8)
    p.add_argument("--seed-offset", type=int, default=C.HELDOUT_SEED_OFFSET, help="first layout's seed")
    p.add_argument("--clearance", type=float, default=0.2, help="narrow below this distance to the edge [m]")
    p.add_argument("--resolution", type=float, default=0.025, help="tile resolution [m]")
    p.add_argument("--backend", default="taichi", choices=("numpy", "taichi", "warp"))
    p.add_argument("--json", help="also write the spans as JSON")
    a = p.parse_args(argv)
    if a.layouts < 1:
        p.error(f"--layouts must be ≥ 1, got {a.layouts}")
    if not a.clearance > 0:
        p.error(f"--clearance must be > 0 m, got {a.clearance}")
    if not a.resolution > 0:
        p.error(f"--resolution must be > 0 m, got {a.resolution}")
    req = [(f, a.seed_offset + k) for f in a.families for k in range(a.layouts)]
    tiles = load_or_solve_many(req, resolution=a.resolution, backend=a.backend, device="cpu")
    print(
        f"| family | layout | chain length [m] | φ(x0*) [m] | narrow spans of d (clearance < {a.clearance:g} m) |"
    )
    print("|---|---|---|---|---|")
    result: dict[str, list[dict]] = {}
    for (family, seed), solved in zip(req, tiles, strict=True):
        spans = narrow_spans(solved, a.clearance)
        length = solved.chain.length
        result.setdefault(family, []).append(
            {"layout": seed, "chain_length": length, "phi_spawn": solved.phi_spawn, "spans": spans}
        )
        text = ", ".join(f"{lo:.2f}–{hi:.2f}" for lo, hi in spans) or "none"
        print(f"| {family} | {seed} | {length:.1f} | {solved.phi_spawn:.1f} | {text} |", flush=True)
    if a.json:
        from leap._io import write_text_atomic

        write_text_atomic(a.json, json.dumps({"clearance": a.clearance, "families": result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
