"""Solving tiles: feasibility (§3), cost fields and φ (§4), the waypoint chain (§5).

``solve_tiles`` batches the eikonal solve over tiles of the same shape and resolution (the
backend API is batched over tiles: ``eikonal_solve(cost (T, H, W), slope (T, H, W, 2),
goal (T, H, W))``), so the accelerated backends solve a whole training set in one call.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from leap._arrays import to_numpy
from leap.api import Backend, get_backend
from leap.terrain import chain as chain_mod
from leap.terrain import cost as cost_mod
from leap.terrain.tile import SolvedTile, Tile

__all__ = ["enable_solve_workers", "per_core_workers", "resolve_backend", "solve_tile", "solve_tiles"]


def resolve_backend(backend: str | Backend | None) -> Backend:
    """A backend instance from a name, an instance, or ``None`` (``$LEAP_BACKEND``, else 'numpy')."""
    if backend is not None and not isinstance(backend, (str, Backend)):
        raise TypeError(
            f"backend must be a backend name, a leap.Backend or None, got {type(backend).__name__}"
        )
    return get_backend(backend)  # type: ignore[arg-type]


def solve_tile(tile: Tile, *, backend: str | Backend | None = None) -> SolvedTile:
    """Solve one tile: feasible mask, cost fields, φ, φ(x0*) and the waypoint chain.

    Args:
        tile: The terrain instance.
        backend: Backend for the eikonal solve (name, instance, or ``None`` for the default).

    Returns:
        The :class:`~leap.terrain.tile.SolvedTile`.

    Raises:
        ValueError: if the goal cell is infeasible or φ(x0*) is not finite (an unreachable goal).
    """
    return solve_tiles([tile], backend=backend)[0]


def _fields(heights: np.ndarray, shape: tuple[int, int], goal_xy, r: float):
    """Feasible mask (§3), cost fields a(x), s(x) (§4) and goal mask of one tile (a pool job)."""
    f = cost_mod.feasible_mask(heights, resolution=r)
    c, s = cost_mod.cost_fields(heights, f, resolution=r)
    return f, c, s, cost_mod.goal_mask_for(shape, goal_xy, resolution=r)


def _chain(phi: np.ndarray, cost: np.ndarray, slope: np.ndarray, r: float, start_xy) -> chain_mod.Chain:
    """The waypoint chain of one solved tile (§5; a pool job)."""
    return chain_mod.trace_chain(phi, cost, slope, resolution=r, start_xy=start_xy)


WORKERS_ENV = "LEAP_SOLVE_WORKERS"
"""Environment variable of the default worker count: an integer ≥ 1, or ``auto``."""


def enable_solve_workers() -> None:
    """Make ``auto`` the default worker count of this process (unless ``$LEAP_SOLVE_WORKERS`` is set).

    The command-line entry points (``leap-train``, ``leap-eval``, ``leap-bench``, ``leap-terrains``,
    ``leap-go2``) call it. A library caller keeps the serial default, because spawned workers re-import
    the caller's main script, which must then guard its top level with ``if __name__ == "__main__":``.
    Such a caller can opt in with ``workers=`` or the variable.
    """
    os.environ.setdefault(WORKERS_ENV, "auto")


def per_core_workers(jobs: int) -> int:
    """One worker process per CPU core, at most 32 and at most ``jobs`` (≥ 1)."""
    return max(1, min(os.cpu_count() or 1, 32, jobs))


def _default_workers(jobs: int) -> int:
    """Processes for ``jobs`` per-tile CPU jobs from ``$LEAP_SOLVE_WORKERS``: unset → 1; an integer
    n → min(n, jobs); ``auto`` → one per core (at most 32) once there are ≥ 8 jobs, serial below that
    (a spawned worker costs ≈ 1 s to start)."""
    env = os.environ.get(WORKERS_ENV, "").strip().lower()
    if not env:
        return 1
    if env == "auto":
        return 1 if jobs < 8 else per_core_workers(jobs)
    try:
        n = int(env)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"${WORKERS_ENV} must be an integer ≥ 1 or 'auto', got {env!r}")
    return max(1, min(n, jobs))


class _Pool:
    """``map(fn, args) = [fn(*a) for a in args]``, in this process or over ``workers`` spawned processes
    (spawn, not fork: the caller may hold CUDA, Taichi or Warp state that a forked child must not
    inherit). The processes start on the first parallel map and serve every later one."""

    def __init__(self, workers: int) -> None:
        self.workers, self._executor = workers, None

    def map(self, fn, args: list[tuple]) -> list:
        if self.workers <= 1 or len(args) <= 1:
            return [fn(*a) for a in args]
        if self._executor is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._executor = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"))
        chunk = max(1, len(args) // (4 * self.workers))
        return list(self._executor.map(fn, *zip(*args, strict=True), chunksize=chunk))

    def __enter__(self) -> _Pool:
        return self

    def __exit__(self, *exc) -> None:
        if self._executor is not None:
            self._executor.shutdown()


def solve_tiles(
    tiles: Sequence[Tile],
    *,
    backend: str | Backend | None = None,
    device: str | None = None,
    workers: int | None = None,
) -> list[SolvedTile]:
    """Solve many tiles, batching the eikonal solve per (shape, resolution) group.

    The per-tile CPU stages around the solve (feasibility and cost fields before it, the chain after
    it: ≈ 0.3 s per 640 × 400 tile on a 2-core CPU, mostly the chain's descent) run in ``workers``
    processes, so a 500-tile training pool does not wait minutes on one core while the GPU idles.

    Args:
        tiles: Terrain instances (any mix of shapes and resolutions).
        backend: Backend for the eikonal solve (name, instance, or ``None`` for the default).
        device: Torch device the eikonal inputs are placed on ('cpu', 'cuda', 'cuda:1'), for
            backends that take torch tensors; ``None`` passes NumPy arrays. A GPU training or
            evaluation process passes its device, so the solve runs there (and a backend with one
            arch per process, Taichi, starts on the right one).
        workers: Processes for the per-tile CPU stages (1: in this process); ``None``:
            ``$LEAP_SOLVE_WORKERS`` (``auto``: one per core for ≥ 8 tiles; the command-line tools set
            it, :func:`enable_solve_workers`), else 1. The result does not depend on it.

    Returns:
        One :class:`~leap.terrain.tile.SolvedTile` per input tile, in order.
    """
    tiles = list(tiles)
    for i, t in enumerate(tiles):
        if not isinstance(t, Tile):
            raise TypeError(f"tiles[{i}] must be a leap.terrain.Tile, got {type(t).__name__}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers must be an integer ≥ 1 or None, got {workers!r}")
    be = resolve_backend(backend)
    n_workers = workers if workers is not None else _default_workers(len(tiles))
    groups: dict[tuple[tuple[int, int], float], list[int]] = {}
    for i, t in enumerate(tiles):
        groups.setdefault((t.shape, t.resolution), []).append(i)
    out: list[SolvedTile | None] = [None] * len(tiles)
    with _Pool(n_workers) as pool:
        for (_, r), idx in groups.items():
            _solve_group(tiles, idx, r, be, device, pool, out)
    return out  # type: ignore[return-value]


def _solve_group(
    tiles: list[Tile],
    idx: list[int],
    r: float,
    be: Backend,
    device: str | None,
    pool: _Pool,
    out: list[SolvedTile | None],
) -> None:
    """Solve the tiles ``idx`` (one shape, resolution ``r``) into ``out``."""
    fields = pool.map(_fields, [(tiles[i].heights, tiles[i].shape, tiles[i].goal_xy, r) for i in idx])
    for i, (f, _, _, g) in zip(idx, fields, strict=True):
        if not f[g].all():
            t = tiles[i]
            raise ValueError(
                f"{t.family} seed {t.seed}: the goal cell {t.goal_xy} is infeasible at r = {r:g} m"
            )
    feas, costs, slopes, goals = (list(a) for a in zip(*fields, strict=True))
    inputs = [np.stack(costs), np.stack(slopes), np.stack(goals)]
    if device is not None and be.accepts_torch:
        import torch

        inputs = [torch.from_numpy(a).to(device) for a in inputs]
    res = be.eikonal_solve(*inputs, resolution=r)
    phis = [np.ascontiguousarray(p, dtype=np.float32) for p in to_numpy(res.phi)]
    phi_spawns = []
    for k, i in enumerate(idx):
        t = tiles[i]
        ix, iy = t.cell_of(t.spawn_xy)
        phi_spawns.append(float(phis[k][iy, ix]))
        if not np.isfinite(phi_spawns[-1]):
            raise ValueError(
                f"{t.family} seed {t.seed}: φ(x0*) is not finite at r = {r:g} m "
                f"(the goal is unreachable from the spawn {t.spawn_xy})"
            )
    chains = pool.map(
        _chain,
        [(phis[k], costs[k], slopes[k], r, tiles[i].spawn_xy) for k, i in enumerate(idx)],
    )
    for k, i in enumerate(idx):
        out[i] = SolvedTile(
            tile=tiles[i],
            feasible=feas[k],
            cost=costs[k],
            slope=slopes[k],
            phi=phis[k],
            chain=chains[k],
            phi_spawn=phi_spawns[k],
            sweeps=int(res.sweeps[k]),
            residual=float(res.residual[k]),
        )
