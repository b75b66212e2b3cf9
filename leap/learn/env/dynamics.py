"""Body actuation and unicycle dynamics on the heightmap (§6, 10 Hz).

Pure functions on (N, ...) tensors; the per-episode actuation parameters live in
:class:`Actuation`. The pipeline of one control step:

1. :func:`squash_actions` maps the raw (unbounded Gaussian) action to the command ranges;
2. the body channels are scaled by the per-episode factors and smoothed by the EMA
   u_t = α·a_t + (1 − α)·u_{t−1} (:meth:`Actuation.smooth`);
3. :func:`integrate_body` moves the point body centre in sub-steps of at most one cell, applying
   the blocked rule, then the fall rule (§6);
4. :func:`body_attitude` gives the body rotation from the heading and the terrain normal averaged
   over the footprint disk.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch

from leap import constants as C
from leap.learn.env._device import constant, offset_grid, plain_tensors
from leap.learn.env.tiles import TilePool

__all__ = [
    "Actuation",
    "BodyStep",
    "body_attitude",
    "border_band",
    "disk_cells",
    "integrate_body",
    "squash_actions",
    "substeps",
    "wrap_angle",
]

_LO = (C.V_MIN, -C.YAW_RATE_MAX, -C.GIMBAL_RATE_MAX, -C.GIMBAL_RATE_MAX)
_HI = (C.V_MAX, C.YAW_RATE_MAX, C.GIMBAL_RATE_MAX, C.GIMBAL_RATE_MAX)


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles [rad] into [−π, π)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def squash_actions(raw: torch.Tensor) -> torch.Tensor:
    """Map raw actions to the command ranges with an affine tanh (§6).

    Channel c: ``lo_c + (hi_c − lo_c)·(tanh(a_c) + 1)/2``: v ∈ [−0.3, 1.5] m/s, ψ̇ ∈ [−1.5, 1.5]
    rad/s, pan and tilt rates ∈ [−0.9, 0.9] rad/s. Smooth, monotone, saturating; for the symmetric
    channels it is ``max·tanh(a)``; for v, a = 0 gives the range centre 0.6 m/s (walking forward).

    Args:
        raw: Raw actions, shape (N, 4), float32, any real values.

    Returns:
        Commands (v [m/s], ψ̇ [rad/s], pan rate [rad/s], tilt rate [rad/s]), shape (N, 4), float32.
    """
    lo, half_span = _squash_constants(raw.device)
    return lo + half_span * (torch.tanh(raw) + 1.0)


@functools.lru_cache(maxsize=8)
def _squash_constants(device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """``lo`` and ``(hi − lo)·0.5`` as float32 tensors on ``device``, made once (``new_tensor`` per
    step is a host-to-device copy that syncs a GPU). The same float32 ops as the inline form, so
    the squash is bit-identical to ``lo + (hi − lo)·0.5·(tanh(a) + 1)``."""
    lo, hi = constant(_LO, device), constant(_HI, device)
    with plain_tensors():
        return lo, (hi - lo) * 0.5


@dataclass(eq=False)
class Actuation:
    """Per-episode actuation randomisation and EMA state of the body channels (§6).

    Attributes:
        speed_scale: Factor on the forward-speed command, shape (N,), float32, U[0.5, 1].
        yaw_scale: Factor on the yaw-rate command, shape (N,), float32, U[0.5, 1].
        alpha: EMA coefficient α, shape (N,), float32, U[0.15, 0.45].
        u: Smoothed body command (v [m/s], ψ̇ [rad/s]), shape (N, 2), float32; 0 at episode start.
    """

    speed_scale: torch.Tensor
    yaw_scale: torch.Tensor
    alpha: torch.Tensor
    u: torch.Tensor

    @classmethod
    def zeros(cls, num_envs: int, device: torch.device | str = "cpu") -> Actuation:
        z = torch.zeros(num_envs, dtype=torch.float32, device=device)
        return cls(
            speed_scale=z.clone() + 1,
            yaw_scale=z.clone() + 1,
            alpha=z.clone() + 1,
            u=torch.zeros(num_envs, 2, dtype=torch.float32, device=device),
        )

    def resample(self, mask: torch.Tensor, generator: torch.Generator) -> None:
        """Draw new factors for the environments in ``mask`` (N,) bool and zero their EMA (in place).

        Draws for every environment (then keeps those in ``mask``), so the random stream does not
        depend on which environments finished.
        """
        n, dev = mask.shape[0], mask.device

        def uniform(lo_hi: tuple[float, float]) -> torch.Tensor:
            lo, hi = lo_hi
            return lo + (hi - lo) * torch.rand(n, generator=generator, device=dev)

        for name, rng in (
            ("speed_scale", C.ACTUATION_SCALE_RANGE),
            ("yaw_scale", C.ACTUATION_SCALE_RANGE),
            ("alpha", C.BODY_EMA_RANGE),
        ):
            setattr(self, name, torch.where(mask, uniform(rng), getattr(self, name)))
        self.u = torch.where(mask[:, None], torch.zeros_like(self.u), self.u)

    def smooth(self, command: torch.Tensor) -> torch.Tensor:
        """Scale and smooth the body command; update and return ``u`` (N, 2).

        Args:
            command: Squashed (v, ψ̇) [m/s, rad/s], shape (N, 2), float32.
        """
        target = command * torch.stack([self.speed_scale, self.yaw_scale], dim=-1)
        a = self.alpha[:, None]
        self.u = a * target + (1.0 - a) * self.u  # u_t = α·a_t + (1 − α)·u_{t−1}
        return self.u

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k).clone() for k in ("speed_scale", "yaw_scale", "alpha", "u")}

    def load_state_dict(self, d: dict[str, torch.Tensor]) -> None:
        for k in ("speed_scale", "yaw_scale", "alpha", "u"):
            cur = getattr(self, k)
            setattr(self, k, torch.as_tensor(d[k], dtype=cur.dtype).to(cur.device).clone().reshape(cur.shape))


def substeps(resolution: float, dt: float = C.DT) -> int:
    """Sub-steps per control step so that one never moves more than one cell at top speed (§6).

    A constant (not per batch) so that an environment's trajectory never depends on the others.
    """
    return max(1, math.ceil(max(abs(C.V_MIN), C.V_MAX) * dt / resolution - 1e-9))


def block_radius(resolution: float) -> float:
    """Radius [m] around a sub-step target whose too-high cells block it (§6 rule 1).

    §6 motivates its 0.2 m as "the 0.15 m footprint grown by two cells, which covers F's margin
    around a wall" — at the native 0.025 m cells. F's margin is itself measured in cells (the 3 × 3
    untraversable rule marks the cell next to a wall, the dilation adds the footprint), so on a
    coarser grid a fixed 0.2 m no longer covers it and walking into a wall could count as a fall.
    The radius is therefore footprint + 2 cells, never less than the spec's 0.2 m: exactly 0.2 m at
    r = 0.025 m, 0.25 m at 0.05 m, 0.35 m at 0.1 m.
    """
    return max(C.BLOCK_RADIUS, C.FOOTPRINT_RADIUS + 2.0 * resolution)


def disk_cells(
    pool: TilePool, tile: torch.Tensor, xy: torch.Tensor, radius: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The in-tile cells whose centres lie within ``radius`` of each point.

    Args:
        pool: The tile pool.
        tile: Tile index per environment, shape (N,), int64.
        xy: Points [m], shape (N, 2), float32.
        radius: Disk radius [m].

    Returns:
        ``(ix, iy, mask)``, each shape (N, B) with B = (2·ceil(radius/r) + 3)²: candidate cell
        indices (clamped into the tile) and which of them are in the disk and in the tile.
    """
    clamped, _, mask = _disk_at(pool, xy, torch.floor(xy / pool.resolution), radius)
    return clamped[0], clamped[1], mask


def _disk_at(
    pool: TilePool, xy: torch.Tensor, cell: torch.Tensor, radius: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`disk_cells` given ``cell = floor(xy / r)`` (N, 2), float.

    x and y run as one (2, N, B) tensor of coordinate planes (a contiguous plane per axis:
    vectorised on a CPU, coalesced on a GPU) and the offsets come from a per-device cache: 13
    kernels where separate x / y tensors and a fresh arange/meshgrid took 31
    (docs/environment.md "Step cost"). The arithmetic per element is unchanged, so the mask is
    bit-identical.

    Returns:
        ``(cells, inside, mask)``: the candidate cells clamped into the tile, (2, N, B) int64
        (row 0 x, row 1 y); which are inside the tile, (N, B) bool; which are inside and in the
        disk, (N, B) bool. Candidate ``B // 2`` is the point's own cell (offset (0, 0)).
    """
    h, w = pool.shape
    r = pool.resolution
    k = math.ceil(radius / r) + 1
    c = cell.long().T[:, :, None] + offset_grid(k, xy.device)[:, None, :]  # (2, N, B)
    d = (c.to(xy.dtype) + 0.5) * r - xy.T[:, :, None]  # cell centre − point
    lo = constant(((0,), (0,)), xy.device, torch.int64)[:, :, None]  # (2, 1, 1)
    hi = constant(((w - 1,), (h - 1,)), xy.device, torch.int64)[:, :, None]
    clamped = torch.clamp(c, lo, hi)
    inside = (clamped == c).all(dim=0)  # 0 ≤ cx < W and 0 ≤ cy < H
    mask = ((d * d).sum(dim=0) <= radius * radius) & inside  # dx² + dy² (a 2-term sum: exact order)
    return clamped, inside, mask


def border_band(pool: TilePool, xy: torch.Tensor) -> torch.Tensor:
    """Points off the tile or in F's border band: cells whose centre lies within the 0.15 m
    footprint of a cell centre outside the tile (§3), shape (N,), bool. A fall there is
    'leaving the tile' (§6 rule 3)."""
    h, w = pool.shape
    cell = torch.floor(xy / pool.resolution)  # (ix, iy)
    # Nearest outside centre along each axis: (ix + 1)·r to the left, (W − ix)·r to the right
    # (x and y together: 8 kernels where separate axes took 13; min is exact, so bit-identical).
    far = constant((float(w), float(h)), xy.device, xy.dtype)
    gap = torch.minimum(cell + 1, far - cell).amin(dim=-1) * pool.resolution
    return gap <= C.FOOTPRINT_RADIUS * (1 + 1e-9)


@dataclass(eq=False)
class BodyStep:
    """Result of :func:`integrate_body` (all shape (N,) unless noted).

    Attributes:
        xy: New body-centre position [m], shape (N, 2), float32 (the fall point on a fall).
        yaw: New heading [rad], float32, in [−π, π).
        fall: The centre entered F this step (a drop, an overhang, or off the tile), bool.
        out_of_tile: The fall is into F's border band or beyond (:func:`border_band`): leaving
            the tile, bool.
        blocked: At least one sub-step was blocked by a wall, bool.
        speed: Signed distance actually travelled along the heading / dt [m/s], float32.
    """

    xy: torch.Tensor
    yaw: torch.Tensor
    fall: torch.Tensor
    out_of_tile: torch.Tensor
    blocked: torch.Tensor
    speed: torch.Tensor


def integrate_body(
    pool: TilePool,
    tile: torch.Tensor,
    xy: torch.Tensor,
    yaw: torch.Tensor,
    v: torch.Tensor,
    yaw_rate: torch.Tensor,
    *,
    dt: float = C.DT,
) -> BodyStep:
    """Unicycle integration with the blocked and fall rules (§6).

    Each of the n = :func:`substeps` sub-steps turns by ψ̇·dt/n and moves v·dt/n along the
    sub-step's mid heading to p'. With z_foot the terrain height of the current centre cell:

    1. **blocked** if any in-tile cell whose centre lies within 0.2 m of p' is higher than
       z_foot + Δh_max — the body stays (yaw still turns);
    2. otherwise a p' in F (infeasible, or off the tile) is a **fall**: the body moves to p' and
       stops there for the rest of the step;
    3. otherwise the body moves to p'.

    Args:
        pool: Tile pool.
        tile: Tile index per environment, shape (N,), int64.
        xy: Body-centre position [m], shape (N, 2), float32.
        yaw: Heading ψ [rad], shape (N,), float32.
        v: Forward speed [m/s], shape (N,), float32, |v| ≤ 1.5.
        yaw_rate: ψ̇ [rad/s], shape (N,), float32.
        dt: Control period [s].
    """
    # A sub-step is ~45 kernels (it was ~125; docs/environment.md "Step cost"):
    # * every sub-step's heading and displacement are computed at once before the loop;
    # * the blocking disk around the target contains the target's own cell (candidate B // 2),
    #   so one clamped gather serves the blocking test, the feasibility lookup and the next
    #   sub-step's foot height (the target's height where the body moved: the cell
    #   height_at(xy) would read);
    # * a body falls at most once and then stays at the fall point, so the border-band test runs
    #   once after the loop on the final position (the same point, hence the same cell).
    # Same float32 ops per element, so the trajectory is bit-identical to the plain per-sub-step
    # formulation of the docstring.
    n_sub = substeps(pool.resolution, dt)
    radius = block_radius(pool.resolution)
    h_step = dt / n_sub
    h, w = pool.shape
    mid = constant(tuple(k + 0.5 for k in range(n_sub)), v.device, yaw.dtype)  # (n_sub,)
    heading = yaw[:, None] + (yaw_rate * h_step)[:, None] * mid  # (N, n_sub), sub-step mid headings
    advance = v * h_step
    steps = advance[:, None, None] * torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)
    base = (tile * (h * w))[:, None]  # flat index of each env's tile, (N, 1)
    moving = v != 0  # still moving: not fallen (a zero command never moves)
    blocked_any = torch.zeros_like(moving)
    travelled = torch.zeros_like(v)
    foot = pool.height_at(tile, xy, outside=float("-inf"))
    for k in range(n_sub):
        target = xy + steps[:, k]
        cells, inside, mask = _disk_at(pool, target, torch.floor(target / pool.resolution), radius)
        flat = base + cells[1] * w + cells[0]  # (N, B)
        hd = torch.take(pool.heights, flat)
        centre = mask.shape[1] // 2
        too_high = (mask & (hd > (foot + C.DH_MAX)[:, None])).any(dim=1)
        blocked_any = blocked_any | (moving & too_high)
        go = moving & ~too_high
        in_tile = inside[:, centre]
        falls = go & ~(in_tile & torch.take(pool.feasible, flat[:, centre]))
        xy = torch.where(go[:, None], target, xy)
        foot = torch.where(go, torch.where(in_tile, hd[:, centre], -math.inf), foot)
        travelled = travelled + torch.where(go, advance, 0.0)
        moving = moving & ~falls
    fallen = (v != 0) & ~moving
    return BodyStep(
        xy=xy,
        yaw=wrap_angle(yaw + yaw_rate * dt),
        fall=fallen,
        out_of_tile=fallen & border_band(pool, xy),
        blocked=blocked_any,
        speed=travelled / dt,
    )


def body_attitude(pool: TilePool, tile: torch.Tensor, xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Body-to-world rotation from the heading and the footprint-averaged terrain normal (§6).

    The body z axis is the mean of the unit terrain normals (central differences of h, one-sided
    by edge replication at the tile border) over the in-tile cells whose centres lie within the
    0.15 m footprint of the centre, renormalised; (0, 0, 1) off the tile. The body x axis is the
    heading (cos ψ, sin ψ, 0) projected onto the plane normal to z; y = z × x. So yaw is exactly
    ψ and roll/pitch follow the terrain.

    Args:
        pool: Tile pool.
        tile: Tile index per environment, shape (N,), int64.
        xy: Body-centre position [m], shape (N, 2), float32.
        yaw: Heading ψ [rad], shape (N,), float32.

    Returns:
        Rotation matrices, shape (N, 3, 3), float32, columns = body x, y, z axes in the world frame.
    """
    r = pool.resolution
    h, w = pool.shape
    dev = xy.device
    cells, _, mask = _disk_at(pool, xy, torch.floor(xy / r), C.FOOTPRINT_RADIUS)  # = disk_cells
    # The four neighbours (x+1, x−1, y+1, y−1) of every disk cell in one clamped gather: cells as
    # (2, N, B, 4) coordinate planes (see _disk_at), heights (N, B, 4).
    nb = cells[..., None] + constant(_NEIGHBOURS, dev, torch.int64)[:, None, None, :]
    lo = constant(((0,), (0,)), dev, torch.int64)[:, :, None, None]
    hi = constant(((w - 1,), (h - 1,)), dev, torch.int64)[:, :, None, None]
    nb = torch.clamp(nb, lo, hi)
    hn = pool.cells(pool.heights, tile, nb[0], nb[1])
    g = (hn[..., 0::2] - hn[..., 1::2]) / (2 * r)  # (∂h/∂x, ∂h/∂y), central differences
    nrm = torch.cat([-g, torch.ones_like(g[..., :1])], dim=-1)
    nrm = nrm / nrm.norm(dim=-1, keepdim=True)
    z_axis = (nrm * mask[..., None]).sum(dim=1)
    z_axis = torch.where(mask.any(dim=1, keepdim=True), z_axis, constant((0.0, 0.0, 1.0), dev))
    z_axis = z_axis / z_axis.norm(dim=-1, keepdim=True)
    head = torch.stack([torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)], dim=-1)
    x_axis = head - (head * z_axis).sum(-1, keepdim=True) * z_axis
    x_axis = x_axis / x_axis.norm(dim=-1, keepdim=True)
    y_axis = torch.linalg.cross(z_axis, x_axis, dim=-1)
    return torch.stack([x_axis, y_axis, z_axis], dim=-1)


_NEIGHBOURS = ((1, -1, 0, 0), (0, 0, 1, -1))
"""Cell offsets of the central differences in :func:`body_attitude` as (x row, y row): the
neighbours x+1, x−1, y+1, y−1."""
