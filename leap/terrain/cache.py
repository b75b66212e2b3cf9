"""On-disk cache of solved tiles (npz), so φ is solved once per (family, seed, resolution).

Entries live in ``$LEAP_CACHE_DIR`` (default ``~/.cache/leap/tiles``) as
``<family>/<family>-s<seed>-r<resolution>-g<GENERATOR_VERSION>-f<FORMAT_VERSION>.npz``, so a
generator change (``leap.terrain.families.GENERATOR_VERSION``) or a format change starts fresh
entries instead of reading stale ones.

An entry stores the solved arrays (feasible, cost, slope, φ, the chain) and a JSON header. On
load the tile is regenerated (cheap: well under a second) and its heights must equal the stored
ones bit for bit; together with zip's CRC-32 of every member and the header check, that detects
corrupt, truncated, stale or mismatched files, which are then re-solved and overwritten — never
a crash. Writes are atomic: the entry is written to a temporary file in the same directory,
flushed to disk, and moved into place with ``os.replace``; a crash mid-write leaves at most a
``*.tmp`` file, which is never read as an entry.
"""

from __future__ import annotations

import json
import logging
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from leap._io import atomic_output
from leap.api import Backend
from leap.terrain.chain import Chain
from leap.terrain.families import GENERATOR_VERSION, generate, validate_request
from leap.terrain.solve import resolve_backend, solve_tiles
from leap.terrain.tile import SolvedTile, Tile

__all__ = [
    "FORMAT_VERSION",
    "cache_path",
    "default_cache_dir",
    "load",
    "load_or_solve",
    "load_or_solve_many",
    "save",
]

FORMAT_VERSION = 1
"""Layout of an entry's arrays and header; bump when it changes."""

_log = logging.getLogger(__name__)

_ARRAYS = ("heights", "feasible", "cost", "slope", "phi", "chain_points", "chain_arclength")


def default_cache_dir() -> Path:
    """``$LEAP_CACHE_DIR`` if set, else ``~/.cache/leap/tiles``."""
    env = os.environ.get("LEAP_CACHE_DIR", "").strip()
    return Path(env).expanduser() if env else Path.home() / ".cache" / "leap" / "tiles"


def cache_path(
    family: str, seed: int, *, resolution: float, cache_dir: str | os.PathLike | None = None
) -> Path:
    """Where the entry for (family, seed, resolution) lives (the file may not exist)."""
    family, seed, resolution = validate_request(family, seed, resolution)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return root / family / f"{family}-s{seed}-r{resolution!r}-g{GENERATOR_VERSION}-f{FORMAT_VERSION}.npz"


def _header(s: SolvedTile, backend: str) -> dict:
    t = s.tile
    return {
        "family": t.family,
        "seed": t.seed,
        "resolution": t.resolution,
        "generator_version": GENERATOR_VERSION,
        "format_version": FORMAT_VERSION,
        "backend": backend,
        "phi_spawn": s.phi_spawn,
        "sweeps": s.sweeps,
        "residual": s.residual,
        "shape": list(t.shape),
    }


def save(solved: SolvedTile, path: str | os.PathLike, *, backend: str = "unknown") -> Path:
    """Write ``solved`` to ``path`` atomically (temporary file in the same directory + ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "heights": solved.tile.heights,
        "feasible": solved.feasible,
        "cost": solved.cost,
        "slope": solved.slope,
        "phi": solved.phi,
        "chain_points": solved.chain.points,
        "chain_arclength": solved.chain.arclength,
    }
    header = np.frombuffer(json.dumps(_header(solved, backend)).encode(), np.uint8)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, header=header, **arrays)
    return path


def load(path: str | os.PathLike, tile: Tile) -> SolvedTile | None:
    """The entry at ``path`` for ``tile``, or ``None`` if missing, unreadable, corrupt or stale.

    Args:
        path: Entry file.
        tile: The freshly generated tile the entry must belong to (heights compared bit for bit).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in (*_ARRAYS, "header")}
        header = json.loads(bytes(data["header"]).decode())
        want = {
            "family": tile.family,
            "seed": tile.seed,
            "resolution": tile.resolution,
            "generator_version": GENERATOR_VERSION,
            "format_version": FORMAT_VERSION,
        }
        if any(header.get(k) != v for k, v in want.items()):
            raise ValueError(f"header {header} does not match {want}")
        h, w = tile.shape
        shapes = {"heights": (h, w), "feasible": (h, w), "cost": (h, w), "slope": (h, w, 2), "phi": (h, w)}
        for k, shp in shapes.items():
            if data[k].shape != shp:
                raise ValueError(f"{k} has shape {data[k].shape}, expected {shp}")
        if data["heights"].dtype != np.float32 or not np.array_equal(data["heights"], tile.heights):
            raise ValueError("stored heights differ from the regenerated tile")
        chain = Chain(points=data["chain_points"], arclength=data["chain_arclength"])
        phi_spawn = float(header["phi_spawn"])
        ix, iy = tile.cell_of(tile.spawn_xy)
        if not (np.isfinite(phi_spawn) and phi_spawn == float(data["phi"][iy, ix])):
            raise ValueError("phi_spawn is inconsistent with phi")
        return SolvedTile(
            tile=tile,
            feasible=data["feasible"].astype(bool),
            cost=data["cost"].astype(np.float32),
            slope=data["slope"].astype(np.float32),
            phi=data["phi"].astype(np.float32),
            chain=chain,
            phi_spawn=phi_spawn,
            sweeps=int(header["sweeps"]),
            residual=float(header["residual"]),
        )
    except (
        OSError,
        EOFError,
        ValueError,
        KeyError,
        TypeError,
        zipfile.BadZipFile,
        json.JSONDecodeError,
    ) as e:
        _log.warning("tile cache entry %s is unusable (%s: %s); re-solving", path, type(e).__name__, e)
        return None


def load_or_solve_many(
    requests: Sequence[tuple[str, int]],
    *,
    resolution: float,
    backend: str | Backend | None = None,
    cache_dir: str | os.PathLike | None = None,
    device: str | None = None,
    workers: int | None = None,
) -> list[SolvedTile]:
    """Solved tiles for many (family, seed) pairs; cache misses are solved in one batch and stored.

    Args:
        requests: (family, seed) pairs.
        resolution: Cell size r [m].
        backend: Backend for the eikonal solve of the misses (name, instance or ``None``).
        cache_dir: Cache root (default :func:`default_cache_dir`).
        device: Torch device of the solve's inputs (see :func:`leap.terrain.solve.solve_tiles`).
        workers: Processes for the per-tile CPU stages of the misses (see
            :func:`~leap.terrain.solve.solve_tiles`).

    Returns:
        One :class:`~leap.terrain.tile.SolvedTile` per request, in order.
    """
    paths = [cache_path(f, s, resolution=resolution, cache_dir=cache_dir) for f, s in requests]
    tiles = [generate(f, s, resolution=resolution) for f, s in requests]
    out: list[SolvedTile | None] = [load(p, t) for p, t in zip(paths, tiles, strict=True)]
    missing = [i for i, s in enumerate(out) if s is None]
    if missing:
        be = resolve_backend(backend)
        for i, solved in zip(
            missing,
            solve_tiles([tiles[i] for i in missing], backend=be, device=device, workers=workers),
            strict=True,
        ):
            save(solved, paths[i], backend=be.name)
            out[i] = solved
    return out  # type: ignore[return-value]


def load_or_solve(
    family: str,
    seed: int,
    *,
    resolution: float,
    backend: str | Backend | None = None,
    cache_dir: str | os.PathLike | None = None,
    device: str | None = None,
) -> SolvedTile:
    """The solved tile for (family, seed, resolution), from the cache or solved and stored.

    Args:
        family: One of ``leap.constants.FAMILIES``.
        seed: Instance seed ≥ 0.
        resolution: Cell size r [m].
        backend: Backend used on a cache miss (name, instance, or ``None`` for the default).
        cache_dir: Cache root (default ``$LEAP_CACHE_DIR`` or ``~/.cache/leap/tiles``).
        device: Torch device of the solve's inputs (see :func:`leap.terrain.solve.solve_tiles`).
    """
    return load_or_solve_many(
        [(family, seed)], resolution=resolution, backend=backend, cache_dir=cache_dir, device=device
    )[0]
