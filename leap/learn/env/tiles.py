"""The tile pool: T solved tiles stacked into device tensors, plus one backend scene (§1–§5).

Every lookup takes continuous world positions and reads the cell that contains the point
(§1: cell (ix, iy) covers x ∈ [ix·r, (ix+1)·r), y ∈ [iy·r, (iy+1)·r)). A point outside the tile's
xy rectangle is infeasible, has φ = +inf and no terrain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from leap import constants as C
from leap.api import Backend, Scene, get_backend

__all__ = ["TilePool", "family_index", "instance_index"]


def family_index(family: Any) -> int:
    """Index of a terrain family in ``leap.constants.FAMILIES`` (a name, or an enum with ``.value``)."""
    name = getattr(family, "value", family)
    if name not in C.FAMILIES:
        raise ValueError(f"unknown terrain family {family!r}; expected one of {C.FAMILIES}")
    return C.FAMILIES.index(name)


def instance_index(seed: int) -> int:
    """Instance one-hot index of a seed: the seed itself for training seeds 0..99 (§2), else −1
    (held-out layouts have no training identity; their instance one-hot is all zeros)."""
    seed = int(seed)
    return seed if seed in C.TRAIN_SEEDS else -1


@dataclass(eq=False)
class TilePool:
    """T solved tiles as stacked tensors on one device (all tiles share (H, W) and r).

    Attributes:
        heights: Terrain heights [m], shape (T, H, W), float32.
        phi: Cost-to-go φ [m], shape (T, H, W), float32, +inf where infeasible/unreachable.
        feasible: Feasible cells (§3), shape (T, H, W), bool.
        chain_points: Waypoint chains start → goal, padded with the last point, shape (T, K, 2),
            float32 [m].
        chain_arclength: Arc length from the chain start, padded with the chain length, shape
            (T, K), float32 [m].
        chain_count: Number of real points per chain, shape (T,), int64.
        chain_length: Total chain length [m], shape (T,), float32.
        phi_spawn: φ(x0*) at the nominal spawn [m], shape (T,), float32, > 0.
        family: Terrain family index into ``FAMILIES``, shape (T,), int64.
        instance: Seed index 0..99 (−1 for held-out seeds), shape (T,), int64.
        goal_xy: Goal position on the ground [m], shape (T, 2), float32.
        goal_z: Terrain height at the goal cell [m], shape (T,), float32.
        resolution: Cell size r [m].
        scene: The backend's raycast scene of ``heights``.
        backend: The backend that built ``scene``.
    """

    heights: torch.Tensor
    phi: torch.Tensor
    feasible: torch.Tensor
    chain_points: torch.Tensor
    chain_arclength: torch.Tensor
    chain_count: torch.Tensor
    chain_length: torch.Tensor
    phi_spawn: torch.Tensor
    family: torch.Tensor
    instance: torch.Tensor
    goal_xy: torch.Tensor
    goal_z: torch.Tensor
    resolution: float
    scene: Scene
    backend: Backend

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_tiles(
        cls, tiles: Sequence[Any], *, backend: Backend | str | None = None, device: str | torch.device = "cpu"
    ) -> TilePool:
        """Stack solved tiles (``leap.terrain.tile.SolvedTile``) into a pool.

        Args:
            tiles: T ≥ 1 solved tiles of one resolution and shape. Each needs ``tile.heights``
                (H, W), ``tile.family``, ``tile.seed``, ``tile.goal_xy``, ``tile.resolution``,
                ``feasible`` (H, W), ``phi`` (H, W), ``chain.points`` (K, 2),
                ``chain.arclength`` (K,) and ``phi_spawn``.
            backend: Backend (or its name) whose scene is built; default ``get_backend()``.
            device: Torch device of the stacked tensors.
        """
        tiles = list(tiles)
        if not tiles:
            raise ValueError("tiles must hold at least one solved tile")
        backend = get_backend(backend)
        device = torch.empty(0, device=device).device  # resolves 'cuda' to 'cuda:N'
        res = float(tiles[0].tile.resolution)
        shape = np.shape(tiles[0].tile.heights)
        heights, phi, feas, chains, arcs = [], [], [], [], []
        phi_spawn, fam, inst, goal_xy, goal_z = [], [], [], [], []
        for k, st in enumerate(tiles):
            t = st.tile
            h = np.asarray(t.heights, np.float32)
            if h.shape != shape or abs(float(t.resolution) - res) > 1e-9:
                raise ValueError(
                    f"tiles[{k}] has shape {h.shape} at r = {t.resolution}; "
                    f"expected {shape} at r = {res} (all tiles must match)"
                )
            p = np.asarray(st.phi, np.float32)
            f = np.asarray(st.feasible, bool)
            if p.shape != shape or f.shape != shape:
                raise ValueError(f"tiles[{k}].phi and .feasible must have shape {shape}")
            pts = np.asarray(st.chain.points, np.float32).reshape(-1, 2)
            arc = np.asarray(st.chain.arclength, np.float32).reshape(-1)
            if len(pts) < 1 or len(arc) != len(pts):
                raise ValueError(f"tiles[{k}].chain needs K ≥ 1 points with K arc lengths")
            ps = float(st.phi_spawn)
            if not (np.isfinite(ps) and ps > 0):
                raise ValueError(f"tiles[{k}].phi_spawn must be finite and > 0, got {ps}")
            gxy = np.asarray(t.goal_xy, np.float64).reshape(2)
            heights.append(h)
            phi.append(np.where(np.isfinite(p) & f, p, np.inf).astype(np.float32))  # φ = +inf on F (§4)
            feas.append(f)
            chains.append(pts)
            arcs.append(arc)
            phi_spawn.append(ps)
            fam.append(family_index(t.family))
            inst.append(instance_index(t.seed))
            goal_xy.append(gxy)
            gx, gy = (int(np.clip(np.floor(gxy[i] / res), 0, shape[1 - i] - 1)) for i in range(2))
            goal_z.append(float(h[gy, gx]))
        kmax = max(2, max(len(c) for c in chains))  # ≥ 2 so interpolation has a segment
        cp = np.stack([np.concatenate([c, np.repeat(c[-1:], kmax - len(c), 0)]) for c in chains])
        ca = np.stack([np.concatenate([a, np.full(kmax - len(a), a[-1], np.float32)]) for a in arcs])
        heights_np = np.stack(heights)

        def dev(x, dtype):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)

        heights_t = dev(heights_np, torch.float32)
        scene = backend.scene(heights_t if backend.accepts_torch else heights_np, resolution=res)
        return cls(
            heights=heights_t,
            phi=dev(np.stack(phi), torch.float32),
            feasible=dev(np.stack(feas), torch.bool),
            chain_points=dev(cp, torch.float32),
            chain_arclength=dev(ca, torch.float32),
            chain_count=dev([len(c) for c in chains], torch.int64),
            chain_length=dev([float(a[-1] - a[0]) for a in arcs], torch.float32),
            phi_spawn=dev(phi_spawn, torch.float32),
            family=dev(fam, torch.int64),
            instance=dev(inst, torch.int64),
            goal_xy=dev(np.stack(goal_xy), torch.float32),
            goal_z=dev(goal_z, torch.float32),
            resolution=res,
            scene=scene,
            backend=backend,
        )

    # -- shape ----------------------------------------------------------------------------------
    @property
    def num_tiles(self) -> int:
        return int(self.heights.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of every tile [cells]."""
        return int(self.heights.shape[1]), int(self.heights.shape[2])

    @property
    def extent(self) -> tuple[float, float]:
        """Tile size (x, y) [m]."""
        h, w = self.shape
        return w * self.resolution, h * self.resolution

    @property
    def device(self) -> torch.device:
        return self.heights.device

    # -- lookups --------------------------------------------------------------------------------
    def cell_of(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The cell containing each point.

        Args:
            xy: World positions [m], shape (..., 2), float32.

        Returns:
            ``(ix, iy, inside)``: cell indices, shape (...), int64 (clamped into the tile so they
            can index safely), and whether the point lies inside the tile, shape (...), bool.
        """
        return self.locate(torch.floor(xy / self.resolution))

    def locate(self, cell: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`cell_of` from floored coordinates ``floor(xy / r)``, shape (..., 2), float.

        The floor runs once on the interleaved (x, y) tensor; the clamp and bounds test run on
        the x and y views with Python-scalar bounds, and ``inside`` is "clamping changed nothing"
        (7 kernels where comparing each bound took 11; NaN and ±inf read as outside, as before).
        Tensor bounds broadcast over a size-2 last dim, or reductions over it, would save two
        more kernels but run 2–5× slower on a CPU (docs/environment.md "Step cost").
        """
        h, w = self.shape
        fx, fy = cell[..., 0], cell[..., 1]
        cx, cy = fx.clamp(0, w - 1), fy.clamp(0, h - 1)
        inside = (cx == fx) & (cy == fy)
        return cx.long(), cy.long(), inside

    def flat_index(self, tile: torch.Tensor, ix: torch.Tensor, iy: torch.Tensor) -> torch.Tensor:
        """Index into a flattened (T, H, W) grid of in-tile cells; ``tile`` (N,) broadcasts over
        the trailing dims of ``ix``, ``iy`` (N, ...). Shape (N, ...), int64."""
        h, w = self.shape
        t = tile.reshape(tile.shape + (1,) * (ix.dim() - tile.dim()))
        return (t * h + iy) * w + ix

    def _gather(
        self, grid: torch.Tensor, tile: torch.Tensor, ix: torch.Tensor, iy: torch.Tensor
    ) -> torch.Tensor:
        return torch.take(grid, self.flat_index(tile, ix, iy))

    def cells(
        self, grid: torch.Tensor, tile: torch.Tensor, ix: torch.Tensor, iy: torch.Tensor
    ) -> torch.Tensor:
        """Read ``grid`` (T, H, W) at integer cells; ``ix``, ``iy`` (N, ...) must lie in the tile;
        ``tile`` (N,) broadcasts over the trailing dims."""
        return self._gather(grid, tile, ix, iy)

    def sample(
        self, grid: torch.Tensor, tile: torch.Tensor, xy: torch.Tensor, outside: float
    ) -> torch.Tensor:
        """Read a per-cell grid at the cells containing continuous points.

        Args:
            grid: A (T, H, W) tensor of this pool (``heights``, ``phi``, ...).
            tile: Tile index per environment, shape (N,), int64.
            xy: World positions [m], shape (N, ..., 2), float32.
            outside: Value for points outside the tile.

        Returns:
            Values, shape (N, ...), of ``grid``'s dtype.
        """
        ix, iy, inside = self.cell_of(xy)
        return torch.where(inside, self._gather(grid, tile, ix, iy), outside)  # scalar: no full-size fill

    def height_at(
        self, tile: torch.Tensor, xy: torch.Tensor, *, outside: float = float("nan")
    ) -> torch.Tensor:
        """Terrain height of the containing cell [m], shape (N, ...); ``outside`` off the tile."""
        return self.sample(self.heights, tile, xy, outside)

    def phi_at(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """φ of the containing cell [m], shape (N, ...); +inf off the tile or where infeasible."""
        return self.sample(self.phi, tile, xy, float("inf"))

    def feasible_at(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Whether the containing cell is feasible, shape (N, ...), bool; False off the tile."""
        ix, iy, inside = self.cell_of(xy)
        return inside & self._gather(self.feasible, tile, ix, iy)

    def chain_point(self, tile: torch.Tensor, difficulty: torch.Tensor) -> torch.Tensor:
        """The chain point at arc-length fraction ``difficulty`` measured from the goal (§5).

        d = 1 is the chain start x0*, d = 0 the goal end; linear interpolation between points.

        Args:
            tile: Tile index per environment, shape (N,), int64.
            difficulty: d ∈ [0, 1], shape (N,), float32.

        Returns:
            Positions [m], shape (N, 2), float32.
        """
        arc = self.chain_arclength[tile]  # (N, K)
        pts = self.chain_points[tile]  # (N, K, 2)
        s = arc[:, -1] - difficulty.clamp(0, 1) * self.chain_length[tile]  # arc length from start
        k = torch.searchsorted(arc.contiguous(), s[:, None].contiguous(), right=True)[:, 0]
        hi = k.clamp(1, arc.shape[1] - 1)
        lo = hi - 1
        a0, a1 = arc.gather(1, lo[:, None])[:, 0], arc.gather(1, hi[:, None])[:, 0]
        w = torch.where(a1 > a0, (s - a0) / (a1 - a0).clamp_min(1e-12), torch.ones_like(s)).clamp(0, 1)
        p0 = pts.gather(1, lo[:, None, None].expand(-1, 1, 2))[:, 0]
        p1 = pts.gather(1, hi[:, None, None].expand(-1, 1, 2))[:, 0]
        return p0 + w[:, None] * (p1 - p0)
