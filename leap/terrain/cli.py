"""``leap-terrains``: generate the terrain families, solve φ, and draw them (paper Figs. 3–4).

Example::

    leap-terrains                                  # five families, seed 0, r = 0.05 m, numpy
    leap-terrains --seed 1000003 --resolution 0.05 --backend taichi --out out/heldout
    leap-terrains --families islands bridges --no-cache
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from leap import cli_checks as cc
from leap import constants as C
from leap.api import BackendError
from leap.terrain import cache
from leap.terrain.families import generate, validate_request
from leap.terrain.figures import save_family_figure, save_overview
from leap.terrain.solve import resolve_backend, solve_tiles

DEFAULT_RESOLUTION = 0.05
"""Figures are solved at 0.05 m by default: all five families take ~18 s with the NumPy reference
on a 2-core CPU machine (0.1 m: ~4 s; the native 0.025 m: ~80 s)."""


Family = Literal[C.FAMILIES]  # type: ignore[valid-type]


@dataclass(frozen=True, kw_only=True)
class TerrainsConfig:
    """Generate LEAP's procedural terrain families (SPEC §2), solve the cost-to-go φ (§4) and its
    waypoint chain (§5), and write one PNG per family plus an overview."""

    families: tuple[Family, ...] = C.FAMILIES
    """Families to draw."""
    seed: int = 0
    """Instance seed (training 0..99, held-out 1000000 + k)."""
    resolution: float = DEFAULT_RESOLUTION
    """Cell size r [m] for φ (native 0.025)."""
    backend: str | None = None
    """Eikonal backend: numpy, taichi, warp (default: $LEAP_BACKEND, else numpy)."""
    out: Path = Path("out/terrains")
    """Output folder."""
    cache_dir: Path | None = None
    """Solved-tile cache (default $LEAP_CACHE_DIR or ~/.cache/leap/tiles)."""
    cache: bool = True
    """Read and write the solved-tile cache (--no-cache: solve φ afresh and do not touch it)."""
    dpi: int = 120
    """PNG resolution."""


PROG = "leap-terrains"
_FLAGS = {"family": "--families", "seed": "--seed", "resolution": "--resolution"}


def check_invocation(cfg: TerrainsConfig) -> None:
    """``CLIError`` (one line naming the flag and the fix) for a family, seed or resolution the
    generator refuses, a ``--dpi`` below 10, an unknown or uninstalled ``--backend``, an ``--out`` or
    ``--cache-dir`` that cannot be created (under a regular file, not writable)."""
    for f in cfg.families:
        try:
            validate_request(f, cfg.seed, cfg.resolution)
        except (ValueError, TypeError) as e:
            raise cc.CLIError(f"{_FLAGS.get(str(e).split()[0], '--families')}: {e}") from None
    if not cfg.families:
        raise cc.CLIError("--families needs at least one family")
    if cfg.dpi < 10:
        raise cc.CLIError(f"--dpi must be ≥ 10, got {cfg.dpi}")
    cc.check_backend(cfg.backend)
    cc.check_output_dir(cfg.out, flag="--out")
    if cfg.cache and cfg.cache_dir is not None:
        cc.check_output_dir(cfg.cache_dir, flag="--cache-dir")


def parse_args(argv: Sequence[str] | None = None) -> TerrainsConfig:
    """``leap-terrains``' arguments (tyro over :class:`TerrainsConfig`; usage errors exit with status 2)."""
    import tyro

    return tyro.cli(
        TerrainsConfig, args=argv, prog=PROG, description=" ".join((TerrainsConfig.__doc__ or "").split())
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``leap-terrains``; returns the process exit status."""
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    args = parse_args(argv)
    # Tiles, backend, output folder and cache: one line naming the flag and the fix, before any tile is built.
    cc.report(PROG, lambda: check_invocation(args))
    try:
        backend = resolve_backend(args.backend)
    except (TypeError, BackendError) as e:
        cc.fail(PROG, e)
    families = list(dict.fromkeys(args.families))

    t0 = time.perf_counter()
    if not args.cache:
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
