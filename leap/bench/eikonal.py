"""``leap-bench eikonal``: tiles/s of the cost-to-go solve, batched over 640 × 400 tiles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leap import constants as C
from leap.bench.common import Common, NoProgress, backend_inputs
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure


@dataclass(frozen=True, kw_only=True)
class EikonalBench(Common):
    """Cost-to-go solves batched over tiles."""

    tiles: int = 500
    """Tiles solved in one batched call (distinct layouts are cycled)."""
    distinct: int = 5
    """Distinct layouts (one per family, cycled) to keep input generation cheap."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m] (0.025 → 640 × 400)."""


def run(cfg: EikonalBench, progress=None) -> list[dict]:
    progress = NoProgress() if progress is None else progress
    from leap import get_backend
    from leap._arrays import finite_checks
    from leap.terrain.cost import cost_fields, feasible_mask, goal_mask_for
    from leap.terrain.families import generate

    costs, slopes, goals = [], [], []
    for k in range(cfg.distinct):
        t = generate(C.FAMILIES[k % len(C.FAMILIES)], k, resolution=cfg.resolution)
        feas = feasible_mask(t.heights, resolution=cfg.resolution)
        c, s = cost_fields(t.heights, feas, resolution=cfg.resolution)
        costs.append(c)
        slopes.append(s)
        goals.append(goal_mask_for(t.heights.shape, t.goal_xy, resolution=cfg.resolution))
    reps = [k % cfg.distinct for k in range(cfg.tiles)]
    cost = np.stack([costs[k] for k in reps])
    slope = np.stack([slopes[k] for k in reps])
    goal = np.stack([goals[k] for k in reps])
    rows = []
    for name in cfg.backends:
        progress.set_description(f"eikonal {name}")
        be = get_backend(name)
        c_in, s_in, g_in = backend_inputs(be, cfg.device, cost, slope, goal)
        info = {}

        def solve():
            res = be.eikonal_solve(c_in, s_in, g_in, resolution=cfg.resolution)  # noqa: B023
            info["sweeps"] = int(np.max(res.sweeps))  # noqa: B023
            info["residual"] = float(np.max(res.residual))  # noqa: B023

        with finite_checks(False):
            tm = measure(solve, device=cfg.device, warmup=min(cfg.warmup, 1), repeats=cfg.repeats)
        rows.append(
            {
                "backend": name,
                "tiles": cfg.tiles,
                "H": cost.shape[1],
                "W": cost.shape[2],
                "ms": tm.median_ms,
                "iqr_ms": tm.spread_ms,
                "tiles_per_s": cfg.tiles / tm.median_ms * 1e3,
                **info,
            }
        )
        progress.update(1)
    return rows


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("eikonal", rows)


CONFIG = EikonalBench
"""This case's options (the ``leap-bench eikonal`` flags)."""
