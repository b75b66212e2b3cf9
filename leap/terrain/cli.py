"""``leap-terrains``: generate the terrain families, solve φ, and draw them (paper Figs. 3–4).

Example::

    leap-terrains                                  # five families, seed 0, r = 0.05 m, numpy
    leap-terrains --seed 1000003 --resolution 0.05 --backend taichi --out out/heldout
    leap-terrains --families islands bridges --no-cache
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from leap import cli_checks as cc
from leap import constants as C
from leap.api import BackendError
from leap.terrain import cache
from leap.terrain.families import generate, validate_request
from leap.terrain.figures import save_family_figure, save_overview
from leap.terrain.solve import resolve_backend, solve_tiles

DEFAULT_RESOLUTION = 0.05
"""Figures are solved at 0.05 m by default: all five families take ~18 s with the NumPy reference
on the 2-core dev box (0.1 m: ~4 s; the native 0.025 m: ~80 s)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="leap-terrains",
        description="Generate LEAP's procedural terrain families (SPEC §2), solve the cost-to-go φ "
        "(§4) and its waypoint chain (§5), and write one PNG per family plus an overview.",
    )
    p.add_argument(
        "--families",
        nargs="+",
        default=list(C.FAMILIES),
        choices=list(C.FAMILIES),
        metavar="FAMILY",
        help=f"families to draw (default: all of {', '.join(C.FAMILIES)})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help=f"instance seed (training 0..99, held-out {C.HELDOUT_SEED_OFFSET} + k; default 0)",
    )
    p.add_argument(
        "--resolution",
        type=float,
        default=DEFAULT_RESOLUTION,
        help=f"cell size r [m] for φ (default {DEFAULT_RESOLUTION}; native {C.TILE_RESOLUTION})",
    )
    p.add_argument(
        "--backend",
        default=None,
        help="eikonal backend: numpy, taichi, warp (default: $LEAP_BACKEND, else numpy)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/terrains"), help="output folder (default out/terrains)"
    )
    p.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="solved-tile cache (default $LEAP_CACHE_DIR or ~/.cache/leap/tiles)",
    )
    p.add_argument("--no-cache", action="store_true", help="solve φ afresh and do not touch the cache")
    p.add_argument("--dpi", type=int, default=120, help="PNG resolution (default 120)")
    return p


PROG = "leap-terrains"


def check_invocation(args) -> None:
    """``CLIError`` (one line naming the flag and the fix) for an unknown or uninstalled ``--backend``,
    an ``--out`` or ``--cache-dir`` that cannot be created (under a regular file, not writable)."""
    cc.check_backend(args.backend)
    cc.check_output_dir(args.out, flag="--out")
    if not args.no_cache and args.cache_dir is not None:
        cc.check_output_dir(args.cache_dir, flag="--cache-dir")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``leap-terrains``; returns the process exit status."""
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        for f in args.families:
            validate_request(f, args.seed, args.resolution)
        if args.dpi < 10:
            raise ValueError(f"--dpi must be ≥ 10, got {args.dpi}")
    except (ValueError, TypeError) as e:
        parser.error(str(e))
    # Backend, output folder and cache: one line naming the flag and the fix, before any tile is built.
    cc.report(PROG, lambda: check_invocation(args))
    try:
        backend = resolve_backend(args.backend)
    except (TypeError, BackendError) as e:
        cc.fail(PROG, e)
    families = list(dict.fromkeys(args.families))

    t0 = time.perf_counter()
    if args.no_cache:
        tiles = [generate(f, args.seed, resolution=args.resolution) for f in families]
        solved = solve_tiles(tiles, backend=backend)
    else:
        solved = cache.load_or_solve_many(
            [(f, args.seed) for f in families],
            resolution=args.resolution,
            backend=backend,
            cache_dir=args.cache_dir,
        )
    t_solve = time.perf_counter() - t0
    out: Path = args.out
    for s in solved:
        path = save_family_figure(s, out / f"{s.tile.family}.png", dpi=args.dpi)
        print(
            f"{s.tile.describe()}; φ(x0*) = {s.phi_spawn:.2f} m, chain {s.chain.length:.1f} m, "
            f"{s.sweeps} sweeps, residual {s.residual:.1e} → {path}"
        )
    overview = save_overview(solved, out / "overview.png", dpi=args.dpi)
    print(
        f"overview → {overview}  ({len(solved)} tiles, backend {backend.name}, "
        f"generate + solve {t_solve:.1f} s, total {time.perf_counter() - t0:.1f} s)"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
