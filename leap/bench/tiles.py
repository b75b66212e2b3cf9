"""``leap-bench tiles``: whole tile solves (feasibility, cost fields, φ, chains), serial and in worker processes."""

from __future__ import annotations

from dataclasses import dataclass

from leap import constants as C
from leap.bench.common import Common, NoProgress
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure


@dataclass(frozen=True, kw_only=True)
class TilesBench(Common):
    """Whole tile solves (feasibility, cost fields, batched φ, chains), serial and in worker processes."""

    tiles: int = 40
    """Distinct tiles solved per call (the families cycled, seeds 0, 1, …)."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m] (0.025 → 640 × 400)."""
    workers: tuple[int, ...] = (1, 0)
    """Worker-process counts of the per-tile CPU stages to compare (0: one per core)."""
    repeats: int = 1
    """Timed calls per case (a call solves every tile; no warm-up beyond the first backend call)."""
    warmup: int = 0
    """Untimed calls before timing."""


def run(cfg: TilesBench, progress=None) -> list[dict]:
    progress = NoProgress() if progress is None else progress
    from leap import get_backend
    from leap._arrays import finite_checks
    from leap.terrain.families import generate
    from leap.terrain.solve import per_core_workers, solve_tiles

    tiles = [
        generate(C.FAMILIES[k % len(C.FAMILIES)], k // len(C.FAMILIES), resolution=cfg.resolution)
        for k in range(cfg.tiles)
    ]
    rows = []
    for name in cfg.backends:
        be = get_backend(name)
        device = cfg.device if be.accepts_torch else None
        with finite_checks(False):
            solve_tiles(tiles[:1], backend=be, device=device, workers=1)  # compile the backend's kernels
        for w in cfg.workers:
            n = w if w > 0 else per_core_workers(cfg.tiles)
            progress.set_description(f"tiles {name} workers={n}")

            def solve():
                with finite_checks(False):
                    solve_tiles(tiles, backend=be, device=device, workers=n)  # noqa: B023

            tm = measure(solve, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
            rows.append(
                {
                    "backend": name,
                    "tiles": cfg.tiles,
                    "H": tiles[0].shape[0],
                    "W": tiles[0].shape[1],
                    "workers": n,
                    "s": tm.median_ms / 1e3,
                    "tiles_per_s": cfg.tiles / tm.median_ms * 1e3,
                }
            )
            progress.update(1)
    return rows


def progress_total(cfg: TilesBench) -> int:
    return len(cfg.backends) * len(cfg.workers)


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("tiles", rows)


CONFIG = TilesBench
"""This case's options (the ``leap-bench tiles`` flags)."""
