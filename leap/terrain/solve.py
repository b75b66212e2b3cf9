"""Solving tiles: feasibility (§3), cost fields and φ (§4), the waypoint chain (§5).

``solve_tiles`` batches the eikonal solve over tiles of the same shape and resolution (the
backend API is batched over tiles: ``eikonal_solve(cost (T, H, W), slope (T, H, W, 2),
goal (T, H, W))``), so the accelerated backends solve a whole training set in one call.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from leap._arrays import to_numpy
from leap.api import Backend, get_backend
from leap.terrain import chain as chain_mod
from leap.terrain import cost as cost_mod
from leap.terrain.tile import SolvedTile, Tile

__all__ = ["resolve_backend", "solve_tile", "solve_tiles"]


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


def solve_tiles(
    tiles: Sequence[Tile], *, backend: str | Backend | None = None, device: str | None = None
) -> list[SolvedTile]:
    """Solve many tiles, batching the eikonal solve per (shape, resolution) group.

    Args:
        tiles: Terrain instances (any mix of shapes and resolutions).
        backend: Backend for the eikonal solve (name, instance, or ``None`` for the default).
        device: Torch device the eikonal inputs are placed on ('cpu', 'cuda', 'cuda:1'), for
            backends that take torch tensors; ``None`` passes NumPy arrays. A GPU training or
            evaluation process passes its device, so the solve runs there (and a backend with one
            arch per process, Taichi, starts on the right one).

    Returns:
        One :class:`~leap.terrain.tile.SolvedTile` per input tile, in order.
    """
    tiles = list(tiles)
    for i, t in enumerate(tiles):
        if not isinstance(t, Tile):
            raise TypeError(f"tiles[{i}] must be a leap.terrain.Tile, got {type(t).__name__}")
    be = resolve_backend(backend)
    groups: dict[tuple[tuple[int, int], float], list[int]] = {}
    for i, t in enumerate(tiles):
        groups.setdefault((t.shape, t.resolution), []).append(i)
    out: list[SolvedTile | None] = [None] * len(tiles)
    for (_, r), idx in groups.items():
        feas, costs, slopes, goals = [], [], [], []
        for i in idx:
            t = tiles[i]
            f = cost_mod.feasible_mask(t.heights, resolution=r)
            c, s = cost_mod.cost_fields(t.heights, f, resolution=r)
            g = cost_mod.goal_mask_for(t.shape, t.goal_xy, resolution=r)
            if not f[g].all():
                raise ValueError(
                    f"{t.family} seed {t.seed}: the goal cell {t.goal_xy} is infeasible at r = {r:g} m"
                )
            feas.append(f)
            costs.append(c)
            slopes.append(s)
            goals.append(g)
        inputs = [np.stack(costs), np.stack(slopes), np.stack(goals)]
        if device is not None and be.accepts_torch:
            import torch

            inputs = [torch.from_numpy(a).to(device) for a in inputs]
        res = be.eikonal_solve(*inputs, resolution=r)
        phis = to_numpy(res.phi)
        for k, i in enumerate(idx):
            t = tiles[i]
            phi = np.ascontiguousarray(phis[k], dtype=np.float32)
            ix, iy = t.cell_of(t.spawn_xy)
            phi_spawn = float(phi[iy, ix])
            if not np.isfinite(phi_spawn):
                raise ValueError(
                    f"{t.family} seed {t.seed}: φ(x0*) is not finite at r = {r:g} m "
                    f"(the goal is unreachable from the spawn {t.spawn_xy})"
                )
            ch = chain_mod.trace_chain(phi, costs[k], slopes[k], resolution=r, start_xy=t.spawn_xy)
            out[i] = SolvedTile(
                tile=t,
                feasible=feas[k],
                cost=costs[k],
                slope=slopes[k],
                phi=phi,
                chain=ch,
                phi_spawn=phi_spawn,
                sweeps=int(res.sweeps[k]),
                residual=float(res.residual[k]),
            )
    return out  # type: ignore[return-value]
