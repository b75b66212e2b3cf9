"""The waypoint chain: descent on φ from the nominal spawn x0* to the goal (SPEC §5).

The chain is a polyline with cumulative arc length. A curriculum spawn at difficulty d ∈ [0, 1]
is the chain point at arc-length fraction d measured from the goal (d = 1: x0*, d = 0: the goal).

Tracing follows the *minimising step of the triangle update* (§4) — the discrete
argmin_d [c(x, d) + ∇φ·d] — not −∇φ, which is the wrong direction under anisotropy. At a point
x inside cell c the tracer takes the minimising step p* of cell c (a vector of length r … r√2
towards the far edge of one of the eight triangles) and tries, in order:

1. **drift**: x → x + h·p*/|p*| with h = min(step, |p*|) (a straight line along the scheme's
   optimal direction; on flat ground the chain is then a straight line to the goal);
2. **vertex**: x → the centre of the better of the two neighbours the step interpolates between
   (the one with the smaller φ among those with positive weight);
3. **re-centre**: x → centre of c → that neighbour centre (always valid, see below).

Every cell a move's segment passes through must have finite φ (so it is feasible, or a goal
cell), and φ may not increase from cell to cell along it. The vertex moves (2, 3) need φ to drop
at every change of cell. A drift may also enter a cell of *equal* φ, at most
``_MAX_LEVEL_ENTRIES`` times per cell: where the metric is not convex (w_h·|∇h|² > a) the optimum
is a zig-zag between two mirrored directions across a region of flat φ, and the chain must be
able to cross that region. Ties between the mirrored directions go to the one closer to the
direction of the nearest goal cell, so the zig-zag straddles the straight line.

The third option always passes: the update's interpolated value is below φ(c), so one of the two
neighbours has φ < φ(c), and a segment from a cell centre to an adjacent centre crosses no other
cell (a diagonal one only touches the two side cells at a corner point, as the 8-neighbour
update itself does). Hence the chain never enters an infeasible cell, φ of the cell under the
chain never increases along it, and tracing terminates. Moves longer than ``step`` are split
into equal pieces ≤ ``step``. Tracing stops in the first cell with φ = 0; the last chain point
is that goal cell's centre.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from leap import constants as C
from leap._arrays import check_int, check_positive, to_float
from leap.eikonal_stencil import NEIGHBOURS, best_step

__all__ = ["Chain", "cells_on_segment", "trace_chain"]

_MAX_LEVEL_ENTRIES = 4
"""How often the chain may enter one cell without φ dropping (a termination guard for zig-zags)."""
_POINT_CLEARANCE = 1e-5
"""Least distance [m] (per axis) from a new chain point to a cell of +inf φ, so float32 rounding
(≤ 1e-6 m on a 16 m tile) can never move a point into one."""
_STEP_MARGIN = 1e-4
"""Relative margin under ``step`` so stored float32 chain steps never exceed it."""


@dataclass(frozen=True, eq=False)
class Chain:
    """A waypoint chain from the spawn x0* (index 0) to the goal (last index) (§5).

    Attributes:
        points: Chain vertices in the world frame [m], shape (K, 2), float32, (x, y); K ≥ 1.
        arclength: Cumulative arc length from the start [m], shape (K,), float32;
            ``arclength[0] == 0``, non-decreasing.
    """

    points: np.ndarray
    arclength: np.ndarray

    def __post_init__(self) -> None:
        points = np.array(self.points, dtype=np.float32)
        arclength = np.array(self.arclength, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 1:
            raise ValueError(f"points must have shape (K, 2) with K ≥ 1, got {points.shape}")
        if arclength.shape != (points.shape[0],):
            raise ValueError(f"arclength must have shape ({points.shape[0]},), got {arclength.shape}")
        if not (np.isfinite(points).all() and np.isfinite(arclength).all()):
            raise ValueError("points and arclength must be finite")
        if arclength[0] != 0.0 or (np.diff(arclength) < 0).any():
            raise ValueError("arclength must start at 0 and be non-decreasing")
        points.flags.writeable = False
        arclength.flags.writeable = False
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "arclength", arclength)

    @classmethod
    def from_points(cls, points: np.ndarray) -> Chain:
        """A chain through ``points`` (shape (K, 2) [m]) with its arc length computed in float64."""
        p = np.asarray(points, np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
            raise ValueError(f"points must have shape (K, 2) with K ≥ 1, got {p.shape}")
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        return cls(points=p, arclength=np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.arclength[-1])

    def at_difficulty(self, d: float | np.ndarray) -> np.ndarray:
        """The chain point at arc-length fraction ``d`` measured from the goal (§5).

        Args:
            d: Difficulty in [0, 1], scalar or any shape; 1 = the start x0*, 0 = the goal.

        Returns:
            Points (x, y) [m], shape ``np.shape(d) + (2,)``, float32, linearly interpolated along
            the polyline at arc length (1 − d)·length from the start.
        """
        raw = np.asarray(d)
        if raw.dtype == np.bool_ or not (
            np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)
        ):
            raise TypeError(f"d must be a real number or array of them in [0, 1], got {d!r}")
        d = raw.astype(np.float64)
        if not np.isfinite(d).all():
            raise ValueError("d must lie in [0, 1] and be finite (no NaN or inf)")
        if d.size and ((d < 0).any() or (d > 1).any()):
            raise ValueError(f"d must lie in [0, 1], got values in [{d.min()}, {d.max()}]")
        s = (1.0 - d) * float(self.arclength[-1])
        arc = self.arclength.astype(np.float64)
        x = np.interp(s, arc, self.points[:, 0].astype(np.float64))
        y = np.interp(s, arc, self.points[:, 1].astype(np.float64))
        return np.stack([x, y], axis=-1).astype(np.float32)


def cells_on_segment(p0: np.ndarray, p1: np.ndarray, resolution: float) -> np.ndarray:
    """The cells a straight segment passes through, in order (exact grid traversal).

    A cell counts when the segment runs through its interior (cells touched only at a corner
    point are skipped), plus the cells containing the two end points (floor convention).

    Args:
        p0, p1: Segment end points (x, y) [m], shape (2,).
        resolution: Cell size r [m].

    Returns:
        Cell indices (ix, iy), shape (M, 2), int64, consecutive duplicates removed.
    """
    u0 = np.asarray(p0, np.float64) / resolution
    u1 = np.asarray(p1, np.float64) / resolution
    du = u1 - u0
    taus = [0.0, 1.0]
    for axis in range(2):
        if du[axis] != 0.0:
            lo, hi = sorted((u0[axis], u1[axis]))
            lines = np.arange(math.floor(lo) + 1, math.ceil(hi))
            taus.extend(((lines - u0[axis]) / du[axis]).tolist())
    taus = np.unique(np.clip(taus, 0.0, 1.0))
    mids = 0.5 * (taus[:-1] + taus[1:])[np.diff(taus) > 1e-12]
    pts = np.concatenate([u0[None], u0 + mids[:, None] * du, u1[None]])
    cells = np.floor(pts).astype(np.int64)
    keep = np.concatenate([[True], (np.diff(cells, axis=0) != 0).any(axis=1)])
    return cells[keep]


def _cell_of(xy: np.ndarray, resolution: float) -> tuple[int, int]:
    return math.floor(xy[0] / resolution), math.floor(xy[1] / resolution)


def _centre(cell: tuple[int, int], resolution: float) -> np.ndarray:
    return (np.asarray(cell, np.float64) + 0.5) * resolution


class _Tracer:
    """Bookkeeping for :func:`trace_chain` on one tile."""

    def __init__(
        self, phi: np.ndarray, cost: np.ndarray, slope: np.ndarray, resolution: float, samples: int
    ) -> None:
        self.phi, self.cost, self.slope = phi, cost, slope
        self.r, self.samples = resolution, samples
        self.h, self.w = phi.shape
        goal_iy, goal_ix = np.nonzero(phi <= 0.0)
        self.goal_centres = (np.stack([goal_ix, goal_iy], axis=-1) + 0.5) * resolution  # (G, 2) [m]
        self.entries: Counter[tuple[int, int]] = Counter()

    def phi_at(self, cell: tuple[int, int]) -> float:
        ix, iy = cell
        if 0 <= ix < self.w and 0 <= iy < self.h:
            return float(self.phi[iy, ix])
        return math.inf

    def step_at(self, cell: tuple[int, int], x: np.ndarray) -> tuple[np.ndarray, tuple[int, int] | None]:
        """The minimising step p* [m] at ``cell`` and the better neighbour it interpolates towards.

        Ties (the zig-zag of a non-convex metric) go to the step most aligned with the direction
        from ``x`` to the nearest goal cell centre.
        """
        goal = self.goal_centres[np.argmin(np.linalg.norm(self.goal_centres - x, axis=1))]
        s = best_step(
            self.phi,
            self.cost,
            self.slope,
            np.array([cell]),
            resolution=self.r,
            samples=self.samples,
            prefer=(goal - x)[None],
        )
        if not np.isfinite(s.value[0]):
            return np.zeros(2), None
        k, t = int(s.k[0]), float(s.t[0])
        options = [(k, 1.0 - t), ((k + 1) % 8, t)]
        nbrs = [
            (cell[0] + int(NEIGHBOURS[i, 0]), cell[1] + int(NEIGHBOURS[i, 1]))
            for i, weight in options
            if weight > 0.0
        ]
        return s.step[0], min(nbrs, key=self.phi_at)

    def plan(self, start: np.ndarray, target: np.ndarray, step: float) -> list[np.ndarray]:
        """The points of a straight move start → target in an odd number of equal pieces ≤ ``step``.

        Points are rounded to float32 (what :class:`Chain` stores), so the checks below see the
        stored chain. An odd count keeps intermediate points off the midpoint of a centre-to-centre
        move, which is a cell edge or corner.
        """
        n = max(1, math.ceil(np.linalg.norm(target - start) / step * (1.0 - 1e-9)))
        n += 1 - n % 2
        return [_f32(start + (target - start) * (i / n)) for i in range(1, n + 1)]

    def cells_of(self, start: np.ndarray, pts: list[np.ndarray]) -> list[tuple[int, int]]:
        """The cells the polyline start → pts passes through, in order, consecutive duplicates removed."""
        cells: list[tuple[int, int]] = [_cell_of(start, self.r)]
        for a, b in zip([start, *pts[:-1]], pts, strict=True):
            for c in cells_on_segment(a, b, self.r)[1:]:
                if (int(c[0]), int(c[1])) != cells[-1]:
                    cells.append((int(c[0]), int(c[1])))
        return cells

    def admissible(self, start: np.ndarray, pts: list[np.ndarray], *, strict: bool) -> bool:
        """Whether the polyline start → pts is an admissible move (see the module docstring).

        Every cell it passes through must have finite φ, and φ must not increase from cell to
        cell. With ``strict``, φ must drop at every change of cell; otherwise a change to a cell
        of equal φ is allowed, at most ``_MAX_LEVEL_ENTRIES`` times per cell, which lets the chain
        zig-zag across the flat φ of a convexified (non-convex metric) region while still
        terminating. Every new point must also keep ``_POINT_CLEARANCE`` from cells of +inf φ, so
        rounding never moves a stored point into one.
        """
        cells = self.cells_of(start, pts)
        values = [self.phi_at(c) for c in cells]
        if not all(math.isfinite(v) for v in values):
            return False
        for a, b, cell in zip(values[:-1], values[1:], cells[1:], strict=True):
            if b > a or (b == a and (strict or self.entries[cell] >= _MAX_LEVEL_ENTRIES)):
                return False
        eps = _POINT_CLEARANCE
        return all(
            math.isfinite(self.phi_at(_cell_of(p + np.array([dx, dy]), self.r)))
            for p in pts
            for dx in (-eps, eps)
            for dy in (-eps, eps)
        )

    def accept(self, start: np.ndarray, pts: list[np.ndarray]) -> None:
        """Count the entries into the cells of an accepted move."""
        self.entries.update(self.cells_of(start, pts)[1:])


def _f32(xy: np.ndarray) -> np.ndarray:
    """``xy`` rounded to float32 (the stored precision), as float64."""
    return np.asarray(xy, np.float32).astype(np.float64)


def trace_chain(
    phi: np.ndarray,
    cost: np.ndarray,
    slope: np.ndarray,
    *,
    resolution: float,
    start_xy,
    step: float = C.CHAIN_STEP,
    samples: int = C.EIKONAL_SAMPLES,
    max_points: int | None = None,
) -> Chain:
    """Trace the waypoint chain by descent on φ from ``start_xy`` to the goal (§5).

    Args:
        phi: Converged cost-to-go of one tile [m], shape (H, W), float32, +inf where unreachable,
            0 on the goal (e.g. ``Backend.eikonal(...)[t]``).
        cost: a(x) used to solve φ, shape (H, W), float32 (+inf on infeasible cells).
        slope: s(x) used to solve φ, shape (H, W, 2), float32.
        resolution: Cell size r [m], > 0.
        start_xy: The spawn x0* (x, y) [m], inside the tile.
        step: Largest distance between consecutive chain points [m], > 0 (§5: 0.1 m).
        samples: K of the triangle update (the solver's, so the directions are its minimisers).
        max_points: Safety cap on the number of chain points; ``None`` = a bound derived from the
            number of reachable cells (each is entered a bounded number of times).

    Returns:
        The :class:`Chain` from ``start_xy`` to the centre of the first goal cell reached.

    Raises:
        ValueError: for bad arguments, or when φ at the start cell is +inf (the start is infeasible
            or not connected to the goal).
        RuntimeError: when φ is not a converged solution of the update (no descent step exists).
    """
    phi = np.asarray(phi)
    if phi.ndim != 2 or min(phi.shape) < 1:
        raise ValueError(f"phi must have shape (H, W), got {phi.shape}")
    if not np.issubdtype(phi.dtype, np.floating):
        raise TypeError(f"phi must be a float array [m], got dtype {phi.dtype}")
    if np.isnan(phi).any():
        raise ValueError("phi must be free of NaN")
    if (phi < 0).any():
        raise ValueError(f"phi must be ≥ 0 (0 on the goal, +inf where unreachable), got min {phi.min()}")
    hw = phi.shape
    cost = np.asarray(cost)
    slope = np.asarray(slope)
    if cost.shape != hw:
        raise ValueError(f"cost must have shape {hw} (as phi), got {cost.shape}")
    if slope.shape != (*hw, 2):
        raise ValueError(f"slope must have shape {(*hw, 2)}, got {slope.shape}")
    for name, arr in (("cost", cost), ("slope", slope)):
        if not np.issubdtype(arr.dtype, np.floating):
            raise TypeError(f"{name} must be a float array, got dtype {arr.dtype}")
    if np.isnan(cost).any() or (cost < 1).any():
        raise ValueError("cost must be ≥ 1 (a(x) = 1 + clearance term) or +inf, and free of NaN")
    if not np.isfinite(slope).all():
        raise ValueError("slope must be finite (no NaN or inf)")
    r = check_positive("resolution", resolution)
    step = to_float("step", step)
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step must be a finite number > 0 [m], got {step}")
    samples = check_int("samples", samples, minimum=2)
    if max_points is not None:
        max_points = check_int("max_points (or None)", max_points, minimum=1)
    x = np.asarray(start_xy, np.float64)
    if x.shape != (2,) or not np.isfinite(x).all():
        raise ValueError(f"start_xy must be a finite (x, y) pair [m], got {start_xy!r}")
    h, w = hw
    if not (0 <= x[0] < w * r and 0 <= x[1] < h * r):
        raise ValueError(f"start_xy {tuple(x.tolist())} lies outside the tile [0, {w * r}) × [0, {h * r}) m")

    # Keep every stored (float32) step ≤ ``step``: aim 1e-4 short of it (10 µm at 0.1 m, far above
    # the float32 rounding of coordinates on a 16 m tile).
    step_eff = step * (1.0 - _STEP_MARGIN)
    tracer = _Tracer(phi, cost, slope, r, int(samples))
    x = _f32(x)
    cell = _cell_of(x, r)
    if not len(tracer.goal_centres):
        raise ValueError("phi has no goal cell (phi == 0)")
    if not math.isfinite(tracer.phi_at(cell)):
        raise ValueError(
            f"phi(start_xy) is +inf: start_xy {tuple(x.tolist())} (cell {cell}) is infeasible "
            "or not connected to the goal"
        )
    if max_points is None:
        per_cell = (_MAX_LEVEL_ENTRIES + 1) * (4 + 4 * math.ceil(2 * math.sqrt(2) * r / step))
        max_points = int(np.isfinite(phi).sum()) * per_cell + 2

    points = [x]
    tracer.entries[cell] += 1

    def take(pts: list[np.ndarray]) -> None:
        tracer.accept(points[-1], pts)
        points.extend(pts)
        if len(points) > max_points:
            raise RuntimeError(f"trace_chain exceeded max_points={max_points}")

    while tracer.phi_at(cell) > 0.0:
        p_star, better = tracer.step_at(cell, x)
        if better is None or not tracer.phi_at(better) < tracer.phi_at(cell):
            raise RuntimeError(
                f"no descent step at cell {cell} (phi = {tracer.phi_at(cell)}): "
                "phi is not a converged solution of the update"
            )
        length = float(np.linalg.norm(p_star))
        drift = tracer.plan(x, x + min(step_eff, length) / length * p_star, step_eff)
        vertex = tracer.plan(x, _centre(better, r), step_eff)
        if tracer.admissible(x, drift, strict=False):  # 1. along the optimal direction
            take(drift)
        elif tracer.admissible(x, vertex, strict=True):  # 2. straight to the better neighbour centre
            take(vertex)
        else:  # 3. back to the cell centre (inside the cell), then to the neighbour centre
            centre = _f32(_centre(cell, r))
            if np.any(centre != x):
                take(tracer.plan(x, centre, step_eff))
            take(tracer.plan(points[-1], _centre(better, r), step_eff))
        x = points[-1]
        cell = _cell_of(x, r)
    goal_centre = _f32(_centre(cell, r))
    if np.linalg.norm(goal_centre - x) > 0.0:
        take(tracer.plan(x, goal_centre, step_eff))
    return Chain.from_points(np.asarray(points))
