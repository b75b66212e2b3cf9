"""The backend interface: four operations, one registry.

Every backend implements the same operations on the same arrays (shapes put the batch first,
§1 of ``docs/spec.md``):

* :meth:`Backend.scene` — build a raycast scene from heightmaps (the column model, §1/§7);
* :meth:`Backend.raycast` — exact first hits of camera rays on the column solid, plus the goal
  marker bit (§7);
* :meth:`Backend.eikonal` / :meth:`Backend.eikonal_solve` — the anisotropic cost-to-go φ by
  Jacobi iteration of the monotone 8-neighbour triangle update (§4);
* :meth:`Backend.belief_reset`, :meth:`Backend.belief_update`, :meth:`Backend.belief_view` —
  the world-aligned belief grids and their yaw-aligned views (§8).

NumPy arrays in give NumPy arrays out for every backend; accelerated backends also take torch
tensors and return torch tensors on the same device, without a host round trip.

The public methods of :class:`Backend` validate their arguments (shapes, dtypes, ranges,
finiteness) and then call the backend's ``_``-prefixed implementation, which may assume valid
input. A backend therefore only writes the kernels.

Backends are looked up by name with :func:`get_backend` (``LEAP_BACKEND`` when no name is
given). The built-in names are registered lazily — ``import leap`` imports neither Taichi nor
Warp — and third-party packages may add their own through the ``leap.backends`` entry-point
group.
"""

from __future__ import annotations

import abc
import importlib
import os
import threading
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from leap import constants as C
from leap._arrays import (
    check_array,
    check_int,
    check_positive,
    check_same_device,
    is_torch,
    value_checks_enabled,
)

Array = Any
"""A ``numpy.ndarray`` or a ``torch.Tensor``."""

__all__ = [
    "Array",
    "Backend",
    "BackendError",
    "BeliefState",
    "EikonalResult",
    "Scene",
    "available_backends",
    "get_backend",
    "register_backend",
]


class BackendError(RuntimeError):
    """A backend is unknown, cannot be imported, or cannot run on the requested device."""


# ------------------------------------------------------------------------------------------------
# Data passed between operations
# ------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class Scene:
    """Heightmaps prepared for raycasting by one backend.

    Attributes:
        heights: Terrain heights [m], shape (T, H, W), float32, as given to
            :meth:`Backend.scene` (``heights[t, iy, ix]``; cell (ix, iy) covers
            x ∈ [ix·r, (ix+1)·r), y ∈ [iy·r, (iy+1)·r), §1).
        resolution: Cell size r [m].
        backend: Name of the backend that built it; a scene is only valid for that backend.
        accel: Backend-specific acceleration structures (conservative, §7).
    """

    heights: Array
    resolution: float
    backend: str
    accel: dict[str, Any] = field(default_factory=dict)

    @property
    def num_tiles(self) -> int:
        return int(self.heights.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of every tile."""
        return int(self.heights.shape[1]), int(self.heights.shape[2])

    @property
    def extent(self) -> tuple[float, float]:
        """Tile size (x, y) [m]."""
        h, w = self.shape
        return w * self.resolution, h * self.resolution


@dataclass(eq=False)
class BeliefState:
    """World-aligned belief grids of one scale for a batch of environments (§8).

    The grid of environment n covers world cells ``origin[n] + (0..L-1)`` along x and y; the
    agent is kept in the centre cell ``L // 2`` by scrolling whole cells.

    Attributes:
        scale: The scale's constants (resolution, decay, diffusion, L, view size).
        stats: Decayed sufficient statistics, shape (N, 5, L, L), float32, channels
            ``(n, S1, S2, G, V)`` = (point weight, Σz [m], Σz² [m²], goal hits, visits),
            indexed ``stats[n, c, iy, ix]`` (rows along world y, as heightmaps).
        origin: World cell index (ix, iy) of stored cell [0, 0], shape (N, 2), int32.
    """

    scale: C.BeliefScale
    stats: Array
    origin: Array

    @property
    def num_envs(self) -> int:
        return int(self.stats.shape[0])


class EikonalResult(NamedTuple):
    """Output of :meth:`Backend.eikonal_solve`.

    Attributes:
        phi: Cost-to-go φ [m-equivalent], shape (T, H, W), float32; +inf where unreachable.
        sweeps: Jacobi sweeps run per tile, shape (T,), int64 (NumPy, on the host).
        residual: Final max |Δφ| over finite cells per tile [m], shape (T,), float64 (host);
            +inf while the last sweep still reached new cells (a moving front never counts as
            converged).
    """

    phi: Array
    sweeps: np.ndarray
    residual: np.ndarray


# ------------------------------------------------------------------------------------------------
# The interface
# ------------------------------------------------------------------------------------------------
_FLOAT = "float32"
_INDEX = ("int32", "int64")


ROTATION_TOL = 1e-4
"""``raycast`` accepts ``rotations`` R with max |RᵀR − I| ≤ this (orthonormal up to the float32 rounding
of composed rotations) and det R > 0 (proper: no reflection)."""


def _check_rotations(rotations: Array) -> None:
    """``ValueError`` naming ``rotations`` unless each matrix is a proper rotation within :data:`ROTATION_TOL`."""
    r = rotations
    if is_torch(r):
        import torch

        gram = r.transpose(-1, -2) @ r - torch.eye(3, dtype=r.dtype, device=r.device)
        err = gram.abs().amax(dim=(-2, -1))
    else:
        gram = np.swapaxes(r, -1, -2) @ r - np.eye(3, dtype=r.dtype)
        err = np.abs(gram).max(axis=(-2, -1))
    worst = int(err.argmax())
    if not float(err[worst]) <= ROTATION_TOL:
        raise ValueError(
            f"rotations must be orthonormal (max |RᵀR − I| ≤ {ROTATION_TOL:g}); rotations[{worst}] has "
            f"max |RᵀR − I| = {float(err[worst]):.3g} (scaled, sheared or zero?)"
        )
    # det R = r₀ · (r₁ × r₂) over the rows: ±1 for an orthonormal R.
    det = (
        r[:, 0, 0] * (r[:, 1, 1] * r[:, 2, 2] - r[:, 1, 2] * r[:, 2, 1])
        - r[:, 0, 1] * (r[:, 1, 0] * r[:, 2, 2] - r[:, 1, 2] * r[:, 2, 0])
        + r[:, 0, 2] * (r[:, 1, 0] * r[:, 2, 1] - r[:, 1, 1] * r[:, 2, 0])
    )
    worst = int(det.argmin())
    if not float(det[worst]) > 0:
        raise ValueError(
            f"rotations must be proper rotations (det R = +1, not a reflection); rotations[{worst}] "
            f"has det R = {float(det[worst]):.3g}"
        )


class Backend(abc.ABC):
    """One implementation of the LEAP operations. Subclasses implement the ``_`` methods."""

    name: ClassVar[str]
    """Registry name ('numpy', 'taichi', 'warp')."""
    accepts_torch: ClassVar[bool] = False
    """Whether torch tensors are accepted (and returned) in place of NumPy arrays."""
    cuda_graph_capturable: ClassVar[bool] = False
    """Whether, with CUDA tensors and value checks off (``leap._arrays.finite_checks(False)``),
    raycast and the belief reset, update and view launch on torch's current stream, with no host
    synchronisation and no allocation outside torch's allocator, so a torch CUDA graph can capture
    them (what ``NavEnv(..., cuda_graphs=True)`` needs)."""

    # -- scene ---------------------------------------------------------------------------------
    def scene(self, heights: Array, *, resolution: float) -> Scene:
        """Build a raycast scene (§1 column model, §7 acceleration maps).

        Args:
            heights: Terrain heights [m], shape (T, H, W), float32, finite.
            resolution: Cell size r [m], > 0.

        Returns:
            A :class:`Scene` for this backend, holding ``heights`` and its acceleration maps.
        """
        self._check_kind({"heights": heights})
        check_array("heights", heights, ("T", "H", "W"), _FLOAT, finite=True)
        if min(heights.shape) < 1:
            raise ValueError(f"heights must have T, H, W ≥ 1, got {tuple(heights.shape)}")
        return self._scene(heights, check_positive("resolution", resolution))

    # -- raycast -------------------------------------------------------------------------------
    def raycast(
        self,
        scene: Scene,
        tile: Array,
        origins: Array,
        rotations: Array,
        directions: Array,
        goals: Array,
        *,
        max_range: float = C.CAMERA_MAX_RANGE,
        out: tuple[Array, Array] | None = None,
    ) -> tuple[Array, Array]:
        """First intersections of camera rays with the column solid S and the goal sphere (§7).

        Ray p of environment n starts at ``origins[n]`` with world direction
        ``rotations[n] @ directions[p]``.

        Args:
            scene: A scene built by this backend.
            tile: Tile index of each environment, shape (N,), int32 or int64, in [0, T).
            origins: Ray origins in the world frame [m], shape (N, 3), float32.
            rotations: Camera-to-world rotations, shape (N, 3, 3), float32: orthonormal (max
                |RᵀR − I| ≤ :data:`ROTATION_TOL` = 1e-4) with det R = +1.
            directions: Unit ray directions in the camera frame, shape (P, 3), float32.
            goals: Goal sphere centre xyz and radius [m], shape (N, 4), float32; radius 0 = none.
            max_range: Range clip [m], > 0.
            out: Optional preallocated ``(ranges, goal_hit)`` to write into.

        Returns:
            ``ranges`` — distance t along the ray to the first hit on S [m], shape (N, P),
            float32; +inf if none within ``max_range``; 0 if the origin is inside S.
            ``goal_hit`` — shape (N, P), bool; True when the ray meets the sphere before the
            terrain and within ``max_range``.
        """
        if not isinstance(scene, Scene) or scene.backend != self.name:
            got = getattr(scene, "backend", type(scene).__name__)
            raise TypeError(f"scene must be a Scene built by the {self.name!r} backend, got {got!r}")
        arrays = {
            "tile": tile,
            "origins": origins,
            "rotations": rotations,
            "directions": directions,
            "goals": goals,
        }
        self._check_kind({"scene.heights": scene.heights, **arrays})
        dims: dict[str, int] = {}
        check_array("tile", tile, ("N",), _INDEX, dims=dims)
        check_array("origins", origins, ("N", 3), _FLOAT, dims=dims, finite=True)
        check_array("rotations", rotations, ("N", 3, 3), _FLOAT, dims=dims, finite=True)
        check_array("directions", directions, ("P", 3), _FLOAT, dims=dims, finite=True)
        check_array("goals", goals, ("N", 4), _FLOAT, dims=dims, finite=True)
        max_range = check_positive("max_range", max_range)
        n, p = dims["N"], dims["P"]
        if n and value_checks_enabled() and (int(tile.min()) < 0 or int(tile.max()) >= scene.num_tiles):
            raise ValueError(
                f"tile must lie in [0, {scene.num_tiles}), got [{int(tile.min())}, {int(tile.max())}]"
            )
        if n and value_checks_enabled() and float(goals[:, 3].min()) < 0:
            raise ValueError("goals[:, 3] (sphere radius) must be ≥ 0")
        if p and value_checks_enabled():
            norm = (directions * directions).sum(-1)
            if float(abs(norm - 1).max()) > 1e-4:
                raise ValueError("directions must be unit vectors (|d| = 1 within 5e-5)")
        if n and value_checks_enabled():
            _check_rotations(rotations)
        if out is not None:
            ranges_out, hit_out = out
            check_array("out[0] (ranges)", ranges_out, (n, p), _FLOAT)
            check_array("out[1] (goal_hit)", hit_out, (n, p), "bool")
        return self._raycast(scene, tile, origins, rotations, directions, goals, max_range, out)

    # -- eikonal -------------------------------------------------------------------------------
    def eikonal_solve(
        self,
        cost: Array,
        slope: Array,
        goal_mask: Array,
        *,
        resolution: float,
        samples: int = C.EIKONAL_SAMPLES,
        tol: float = C.EIKONAL_TOL,
        max_sweeps: int | None = None,
    ) -> EikonalResult:
        """Cost-to-go φ with convergence information (§4).

        Solves min_d [c(x, d) + ∇φ·d] = 0 with c(x, d) = cost(x) + (slope(x)·d)², φ = 0 on
        ``goal_mask``, φ = +inf on infeasible cells (cost = +inf), by Jacobi iteration of the
        8-neighbour triangle update with ``samples`` fixed interpolation points per edge,
        starting from the sentinel, until max |Δφ| < ``tol`` or ``max_sweeps``.

        Args:
            cost: Isotropic cost a(x) ≥ 1, shape (T, H, W), float32; +inf marks infeasible; finite
                values must be < ``EIKONAL_SENTINEL`` = 1e9 (the solver's stand-in for +inf).
            slope: s(x) = sqrt(w_h)·∇h(x), shape (T, H, W, 2), float32 (x, y components), finite.
            goal_mask: Cells with φ = 0, shape (T, H, W), bool.
            resolution: Cell size r [m], > 0.
            samples: K ≥ 2 samples of t ∈ [0, 1] per triangle edge (K = 2: 8-neighbour Dijkstra).
            tol: Convergence threshold on max |Δφ| [m], > 0.
            max_sweeps: Sweep cap; ``None`` = the backend's documented default.

        Returns:
            :class:`EikonalResult` (φ of the same array kind/device as ``cost``).
        """
        self._check_kind({"cost": cost, "slope": slope, "goal_mask": goal_mask})
        dims: dict[str, int] = {}
        check_array("cost", cost, ("T", "H", "W"), _FLOAT, dims=dims, no_nan=True)
        check_array("slope", slope, ("T", "H", "W", 2), _FLOAT, dims=dims, finite=True)
        check_array("goal_mask", goal_mask, ("T", "H", "W"), "bool", dims=dims)
        if value_checks_enabled() and (cost.numel() if is_torch(cost) else cost.size):
            if float(cost.min()) < 1.0:
                raise ValueError(
                    f"cost must be ≥ 1 (a(x) = 1 + clearance term) or +inf, got min {float(cost.min())}"
                )
            # +inf stays +inf; any finite cost must stay below the kernels' stand-in for it.
            if is_torch(cost):
                top = float(cost.nan_to_num(posinf=0.0).max())  # no NaN (checked); +inf → 0 (cost ≥ 1)
            else:
                top = float(np.nan_to_num(cost, posinf=0.0).max())
            if top >= C.EIKONAL_SENTINEL:
                raise ValueError(
                    f"cost: finite values must be < {C.EIKONAL_SENTINEL:g} (EIKONAL_SENTINEL, the solver's "
                    f"stand-in for +inf: larger costs read as unreachable); pass +inf for infeasible "
                    f"cells; got a finite cost of {top:g}"
                )
        resolution = check_positive("resolution", resolution)
        samples = check_int("samples", samples, minimum=2)
        tol = check_positive("tol", tol)
        if max_sweeps is not None:
            max_sweeps = check_int("max_sweeps (or None)", max_sweeps, minimum=1)
        return self._eikonal(cost, slope, goal_mask, resolution, samples, tol, max_sweeps)

    def eikonal(
        self,
        cost: Array,
        slope: Array,
        goal_mask: Array,
        *,
        resolution: float,
        samples: int = C.EIKONAL_SAMPLES,
        tol: float = C.EIKONAL_TOL,
        max_sweeps: int | None = None,
    ) -> Array:
        """Cost-to-go φ, shape (T, H, W), float32, +inf where unreachable (§4).

        Same arguments as :meth:`eikonal_solve`, which also reports sweeps and residuals.
        """
        return self.eikonal_solve(
            cost, slope, goal_mask, resolution=resolution, samples=samples, tol=tol, max_sweeps=max_sweeps
        ).phi

    # -- belief --------------------------------------------------------------------------------
    def belief_init(self, num_envs: int, scale: C.BeliefScale, *, like: Array | None = None) -> BeliefState:
        """Empty belief grids (zero evidence, origin 0) for ``num_envs`` environments.

        Args:
            num_envs: N ≥ 0.
            scale: The belief scale (``leap.constants.FINE`` or ``COARSE``).
            like: An array whose kind and device the state takes (NumPy when ``None``).

        Call :meth:`belief_reset` before the first update to centre the grids on the agents.
        """
        num_envs = check_int("num_envs", num_envs, minimum=0)
        if not isinstance(scale, C.BeliefScale):
            raise TypeError(f"scale must be a leap.constants.BeliefScale, got {type(scale).__name__}")
        L = scale.grid
        if like is not None and is_torch(like):
            if not self.accepts_torch:
                raise TypeError(f"the {self.name!r} backend takes NumPy arrays, got a torch tensor")
            import torch

            stats = torch.zeros((num_envs, 5, L, L), dtype=torch.float32, device=like.device)
            origin = torch.zeros((num_envs, 2), dtype=torch.int32, device=like.device)
        else:
            stats = np.zeros((num_envs, 5, L, L), np.float32)
            origin = np.zeros((num_envs, 2), np.int32)
        return BeliefState(scale=scale, stats=stats, origin=origin)

    def belief_reset(self, state: BeliefState, mask: Array, agent_xy: Array) -> None:
        """Clear the grids of the environments in ``mask`` and centre them on the agent (in place).

        Args:
            state: Belief state to modify.
            mask: Environments to reset, shape (N,), bool.
            agent_xy: Agent body-centre position in the world frame [m], shape (N, 2), float32.
        """
        dims = self._check_state(state, {"mask": mask, "agent_xy": agent_xy})
        check_array("mask", mask, ("N",), "bool", dims=dims)
        check_array("agent_xy", agent_xy, ("N", 2), _FLOAT, dims=dims, finite=True)
        self._belief_reset(state, mask, agent_xy)

    def belief_update(
        self,
        state: BeliefState,
        *,
        agent_xy: Array,
        points: Array,
        point_mask: Array,
        goal_points: Array,
        goal_mask: Array,
    ) -> None:
        """One control step of the belief grids, in place, in the order of §8.

        1. scroll by whole cells so the agent's cell is the centre cell ``L // 2`` (cells
           scrolled in start empty); 2. decay all five statistics by α; 3. one diffusion step
           X ← X + λ·Δ₄X on n, S1, S2 (zero-flux boundary); 4. scatter terrain points
           (n += 1, S1 += z, S2 += z² into the cell containing the point's xy; points outside
           the grid are dropped); 5. G += 1 in the cell of each goal-ray hit on the sphere;
           6. V += 1 in the agent's cell.

        Args:
            state: Belief state (modified in place).
            agent_xy: Agent body-centre position in the world frame [m], shape (N, 2), float32.
            points: Terrain hit points in the world frame [m], shape (N, P, 3), float32.
            point_mask: Which points are real hits, shape (N, P), bool (misses are False).
            goal_points: Goal-ray hit points on the sphere in the world frame [m],
                shape (N, Q, 3), float32.
            goal_mask: Which goal points are real, shape (N, Q), bool.
        """
        arrays = {
            "agent_xy": agent_xy,
            "points": points,
            "point_mask": point_mask,
            "goal_points": goal_points,
            "goal_mask": goal_mask,
        }
        dims = self._check_state(state, arrays)
        check_array("agent_xy", agent_xy, ("N", 2), _FLOAT, dims=dims, finite=True)
        check_array("points", points, ("N", "P", 3), _FLOAT, dims=dims, no_nan=True)
        check_array("point_mask", point_mask, ("N", "P"), "bool", dims=dims)
        check_array("goal_points", goal_points, ("N", "Q", 3), _FLOAT, dims=dims, no_nan=True)
        check_array("goal_mask", goal_mask, ("N", "Q"), "bool", dims=dims)
        self._belief_update(state, agent_xy, points, point_mask, goal_points, goal_mask)

    def belief_view(
        self,
        state: BeliefState,
        *,
        agent_xy: Array,
        yaw: Array,
        foot_z: Array,
        out: Array | None = None,
    ) -> Array:
        """The yaw-aligned view with the exposed channels (μ̂, σ̂, n_c, n_g, n_v) (§8).

        View cell (i, j) has its centre at body-yaw-frame offset ((i − (V−1)/2)·r, (j − (V−1)/2)·r)
        (i along the heading, j to the left) and reads the stored cell containing that point.
        With κ0 = 1 pseudo-observation of flat ground at foot level z_t (σ0 = 1 m):
        μ = (κ0·z_t + S1)/(κ0 + n), σ̂² = max(0, (κ0·(z_t² + σ0²) + S2)/(κ0 + n) − μ²),
        μ̂ = μ − z_t. An unobserved cell reads exactly (0, 1, 0, 0, 0).

        Args:
            state: Belief state (read only).
            agent_xy: Agent body-centre position [m], shape (N, 2), float32.
            yaw: Body yaw ψ [rad], shape (N,), float32.
            foot_z: Foot level z_t [m], shape (N,), float32.
            out: Optional preallocated output, shape (N, 5, V, V), float32.

        Returns:
            View, shape (N, 5, V, V), float32, indexed ``[n, channel, i, j]``; channels
            μ̂ [m], σ̂ [m], n_c, n_g, n_v (raw decayed counts; scaling is a learning choice).
        """
        arrays = {"agent_xy": agent_xy, "yaw": yaw, "foot_z": foot_z}
        dims = self._check_state(state, arrays)
        check_array("agent_xy", agent_xy, ("N", 2), _FLOAT, dims=dims, finite=True)
        check_array("yaw", yaw, ("N",), _FLOAT, dims=dims, finite=True)
        check_array("foot_z", foot_z, ("N",), _FLOAT, dims=dims, finite=True)
        v = state.scale.view
        if out is not None:
            check_array("out", out, (dims["N"], 5, v, v), _FLOAT)
        return self._belief_view(state, agent_xy, yaw, foot_z, out)

    # -- helpers -------------------------------------------------------------------------------
    def _check_kind(self, arrays: dict[str, Array]) -> str:
        where = check_same_device(arrays)
        if where != "numpy" and not self.accepts_torch:
            raise TypeError(f"the {self.name!r} backend takes NumPy arrays; got torch tensors ({where})")
        return where

    def _check_state(self, state: BeliefState, arrays: dict[str, Array]) -> dict[str, int]:
        if not isinstance(state, BeliefState):
            raise TypeError(f"state must be a leap.api.BeliefState, got {type(state).__name__}")
        self._check_kind({"state.stats": state.stats, "state.origin": state.origin, **arrays})
        L = state.scale.grid
        dims: dict[str, int] = {}
        check_array("state.stats", state.stats, ("N", 5, L, L), _FLOAT, dims=dims)
        check_array("state.origin", state.origin, ("N", 2), "int32", dims=dims)
        return dims

    # -- to implement --------------------------------------------------------------------------
    @abc.abstractmethod
    def _scene(self, heights: Array, resolution: float) -> Scene: ...

    @abc.abstractmethod
    def _raycast(
        self,
        scene: Scene,
        tile: Array,
        origins: Array,
        rotations: Array,
        directions: Array,
        goals: Array,
        max_range: float,
        out: tuple[Array, Array] | None,
    ) -> tuple[Array, Array]: ...

    @abc.abstractmethod
    def _eikonal(
        self,
        cost: Array,
        slope: Array,
        goal_mask: Array,
        resolution: float,
        samples: int,
        tol: float,
        max_sweeps: int | None,
    ) -> EikonalResult: ...

    @abc.abstractmethod
    def _belief_reset(self, state: BeliefState, mask: Array, agent_xy: Array) -> None: ...

    @abc.abstractmethod
    def _belief_update(
        self,
        state: BeliefState,
        agent_xy: Array,
        points: Array,
        point_mask: Array,
        goal_points: Array,
        goal_mask: Array,
    ) -> None: ...

    @abc.abstractmethod
    def _belief_view(
        self, state: BeliefState, agent_xy: Array, yaw: Array, foot_z: Array, out: Array | None
    ) -> Array: ...


# ------------------------------------------------------------------------------------------------
# Registry
# ------------------------------------------------------------------------------------------------
_REGISTRY: dict[str, str] = {
    "numpy": "leap.backends.numpy:NumpyBackend",
    "taichi": "leap.backends.taichi:TaichiBackend",
    "warp": "leap.backends.warp:WarpBackend",
}
_INSTANCES: dict[str, Backend] = {}
_LOCK = threading.Lock()
_ENTRY_POINTS_LOADED = False
DEFAULT_BACKEND = "numpy"


def register_backend(name: str, target: str | type[Backend]) -> None:
    """Register a backend under ``name``: a ``"module:Class"`` path (imported on first use) or a class.

    Raises:
        ValueError: ``name`` is not an identifier, or a str ``target`` is not ``"module:Class"``.
        TypeError: ``target`` is neither a str nor a :class:`Backend` subclass.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"backend name must be an identifier, got {name!r}")
    if isinstance(target, str):
        if target.count(":") != 1 or not all(target.partition(":")[::2]):
            raise ValueError(f"target must be a 'module:Class' path or a Backend subclass, got {target!r}")
    elif not (isinstance(target, type) and issubclass(target, Backend)):
        raise TypeError(f"target must be a 'module:Class' path or a Backend subclass, got {target!r}")
    with _LOCK:
        _INSTANCES.pop(name, None)
        _REGISTRY[name] = target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}"


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group="leap.backends"):
        _REGISTRY.setdefault(ep.name, ep.value)


def registered_backends() -> list[str]:
    """Names of all registered backends (importable or not)."""
    _load_entry_points()
    return sorted(_REGISTRY)


def available_backends() -> dict[str, str | None]:
    """Every registered backend mapped to ``None`` if it imports, else the reason it does not."""
    result: dict[str, str | None] = {}
    for name in registered_backends():
        try:
            get_backend(name)
            result[name] = None
        except BackendError as e:
            result[name] = str(e.__cause__ or e)
    return result


def get_backend(name: str | None = None) -> Backend:
    """The backend called ``name`` (default: ``$LEAP_BACKEND``, else ``'numpy'``).

    Backends are imported on first use and cached, so ``import leap`` initialises nothing.

    Raises:
        BackendError: for an unknown name (listing the registered ones) or a backend that
            fails to import (saying why).
        TypeError: ``name`` is neither a str, ``None`` nor a :class:`Backend` instance.
    """
    if name is None:
        name = os.environ.get("LEAP_BACKEND", "").strip() or DEFAULT_BACKEND
    if isinstance(name, Backend):
        return name
    if not isinstance(name, str):
        raise TypeError(f"backend name must be a str (or a Backend instance), got {type(name).__name__}")
    with _LOCK:
        if name in _INSTANCES:
            return _INSTANCES[name]
        _load_entry_points()
        if name not in _REGISTRY:
            raise BackendError(
                f"unknown backend {name!r}; registered backends: {', '.join(sorted(_REGISTRY))}"
            )
        module_name, _, attr = _REGISTRY[name].partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except Exception as e:  # ImportError, or the optional library failing to load
            raise BackendError(
                f"backend {name!r} is registered but unavailable: {type(e).__name__}: {e}. "
                f"Registered backends: {', '.join(sorted(_REGISTRY))}; install the extra with "
                f"`pip install 'leap-nav[{name}]'` if it is one of ours."
            ) from e
        instance = cls()
        _INSTANCES[name] = instance
        return instance
