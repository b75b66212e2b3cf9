"""The public API rejects bad input with errors that name the argument (STYLE: validation at the
boundary), and ``import leap`` stays light (``leap.api`` module docstring)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from leap import constants as C
from leap.api import Backend, BackendError, get_backend, register_backend, registered_backends
from leap.camera import D435, Intrinsics
from leap.terrain import cost as cost_mod
from leap.terrain import generate, load_or_solve
from leap.terrain.chain import Chain, trace_chain


@pytest.fixture(scope="module")
def numpy_backend() -> Backend:
    return get_backend("numpy")


# ------------------------------------------------------------------------------------------------
# Registry
# ------------------------------------------------------------------------------------------------
def test_import_leap_loads_neither_taichi_nor_warp():
    """``import leap`` (and its API, camera and terrain modules) import neither Taichi nor Warp."""
    code = (
        "import sys, leap, leap.api, leap.camera, leap.terrain; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('taichi', 'warp')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_unknown_backend_lists_registered_ones():
    """An unknown name raises BackendError listing every registered backend."""
    with pytest.raises(BackendError, match=r"unknown backend 'nope'") as err:
        get_backend("nope")
    for name in registered_backends():
        assert name in str(err.value)


def test_unavailable_backend_says_why():
    """A registered backend whose module fails to import raises BackendError with the cause."""
    register_backend("broken_for_test", "leap_no_such_module_xyz:Cls")
    with pytest.raises(BackendError, match=r"unavailable: ModuleNotFoundError: .*leap_no_such_module_xyz"):
        get_backend("broken_for_test")


def test_backend_name_must_be_a_string():
    """A non-str backend name is a TypeError naming the type, not an 'unknown backend 3'."""
    with pytest.raises(TypeError, match="backend name must be a str"):
        get_backend(3)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "target", "error", "match"),
    [
        ("bad name", "leap.backends.numpy:NumpyBackend", ValueError, "identifier"),
        ("nocolon", "leap.backends.numpy.NumpyBackend", ValueError, "module:Class"),
        ("notabackend", int, TypeError, "Backend subclass"),
    ],
)
def test_register_backend_rejects_bad_targets(name, target, error, match):
    """register_backend checks the name and the 'module:Class' path or class at once."""
    with pytest.raises(error, match=match):
        register_backend(name, target)


# ------------------------------------------------------------------------------------------------
# Backend methods: integer and number arguments
# ------------------------------------------------------------------------------------------------
def _eikonal_args():
    return (
        np.ones((1, 2, 2), np.float32),
        np.zeros((1, 2, 2, 2), np.float32),
        np.ones((1, 2, 2), bool),
    )


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"samples": 2.5}, TypeError, "samples must be an integer ≥ 2"),
        ({"samples": "9"}, TypeError, "samples must be an integer ≥ 2"),
        ({"samples": True}, TypeError, "samples must be an integer ≥ 2"),
        ({"samples": 1}, ValueError, "samples must be an integer ≥ 2"),
        ({"max_sweeps": 2.5}, TypeError, "max_sweeps"),
        ({"max_sweeps": 0}, ValueError, "max_sweeps"),
        ({"tol": "small"}, TypeError, "tol must be a real number"),
        ({"resolution": None}, TypeError, "resolution must be a real number"),
    ],
)
def test_eikonal_rejects_non_integer_counts(numpy_backend, kwargs, error, match):
    """samples / max_sweeps must be true integers (2.5 was silently truncated to 2 before)."""
    args = {"resolution": 0.1, **kwargs}
    with pytest.raises(error, match=match):
        numpy_backend.eikonal(*_eikonal_args(), **args)


def test_eikonal_rejects_finite_costs_at_the_sentinel(numpy_backend):
    """A finite cost ≥ EIKONAL_SENTINEL (1e9, the kernels' stand-in for +inf) would read as unreachable:
    it is refused naming cost and the bound; +inf and a large cost below the sentinel are accepted."""
    cost, slope, goal = _eikonal_args()
    goal = np.zeros_like(goal)
    goal[0, 0, 0] = True
    for bad in (C.EIKONAL_SENTINEL, 3e9, np.finfo(np.float32).max):
        c = cost.copy()
        c[0, 1, 1] = bad
        with pytest.raises(ValueError, match=r"cost: finite values must be < 1e\+09 .*got a finite cost"):
            numpy_backend.eikonal(c, slope, goal, resolution=0.1)
    c = cost.copy()
    c[0, 1, 1] = np.inf
    c[0, 0, 1] = 1e8
    phi = numpy_backend.eikonal(c, slope, goal, resolution=0.1)
    assert np.isinf(phi[0, 1, 1]) and np.isfinite(phi[0, 0, 1]) and phi[0, 0, 1] > 1e6


def _one_ray(backend, rotations):
    scene = backend.scene(np.zeros((1, 4, 4), np.float32), resolution=0.25)
    n = len(rotations)
    return backend.raycast(
        scene,
        np.zeros(n, np.int32),
        np.full((n, 3), 0.5, np.float32),
        np.asarray(rotations, np.float32),
        np.array([[0.0, 0.0, -1.0]], np.float32),
        np.zeros((n, 4), np.float32),
    )


def _yaw(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (2 * np.eye(3), r"rotations must be orthonormal \(max \|RᵀR − I\| ≤ 0.0001\); rotations\[1\] has"),
        (np.zeros((3, 3)), r"rotations must be orthonormal .*rotations\[1\]"),
        (_yaw(0.3) @ np.diag([1.0, 1.0, 1.001]), r"rotations must be orthonormal"),
        (
            np.diag([1.0, 1.0, -1.0]),
            r"rotations must be proper rotations \(det R = \+1.*rotations\[1\] has det R = -1",
        ),
        (_yaw(0.7)[[1, 0, 2]], r"proper rotations"),
    ],
)
def test_raycast_rejects_non_rotations(numpy_backend, bad, match):
    """rotations must be orthonormal within ROTATION_TOL and proper (det +1): a scaled matrix used to
    scale every range, a zero one gave +inf everywhere, a reflection mirrored the image."""
    with pytest.raises(ValueError, match=match):
        _one_ray(numpy_backend, [np.eye(3), bad])


def test_raycast_accepts_rotations_within_the_tolerance(numpy_backend):
    """Float32 rounding of composed rotations (here a 2e-5 perturbation) is within ROTATION_TOL."""
    from leap.api import ROTATION_TOL

    assert ROTATION_TOL == 1e-4
    near = _yaw(1.1) @ _yaw(-0.4) + 2e-5
    ranges, _ = _one_ray(numpy_backend, [near, _yaw(-2.0)])
    assert ranges.shape == (2, 1) and np.allclose(ranges[:, 0], 0.5, atol=1e-4)


def test_rotation_check_on_torch_tensors():
    """The check works on torch tensors too (the accelerated backends' input), on their device."""
    torch = pytest.importorskip("torch")
    from leap.api import _check_rotations

    good = torch.as_tensor(np.stack([_yaw(0.2), np.eye(3)]), dtype=torch.float32)
    _check_rotations(good)
    with pytest.raises(ValueError, match=r"orthonormal.*rotations\[0\]"):
        _check_rotations(good * torch.tensor([2.0, 1.0])[:, None, None])
    with pytest.raises(ValueError, match=r"proper rotations.*rotations\[1\]"):
        _check_rotations(good * torch.tensor([1.0, -1.0])[:, None, None])


@pytest.mark.parametrize(("num_envs", "error"), [(2.5, TypeError), ("2", TypeError), (-1, ValueError)])
def test_belief_init_num_envs(numpy_backend, num_envs, error):
    """belief_init names num_envs for a non-integer or negative count."""
    with pytest.raises(error, match="num_envs must be an integer ≥ 0"):
        numpy_backend.belief_init(num_envs, C.FINE)


def test_belief_init_accepts_numpy_integers(numpy_backend):
    """A NumPy integer is a valid count (the check is on integrality, not on the Python type)."""
    assert numpy_backend.belief_init(np.int64(2), C.FINE).stats.shape == (2, 5, C.FINE.grid, C.FINE.grid)


# ------------------------------------------------------------------------------------------------
# Camera
# ------------------------------------------------------------------------------------------------
def test_d435_focal_lengths_and_centre_rays():
    """fx = (W/2)/tan(hfov/2) ≈ 105.38, fy ≈ 104.63; the four rays nearest the axis are symmetric."""
    assert D435.fx == pytest.approx(100 / math.tan(math.radians(43.5)))
    assert D435.fx == pytest.approx(105.38, abs=5e-3)
    assert D435.fy == pytest.approx(104.63, abs=5e-3)
    d = D435.directions().astype(np.float64).reshape(D435.height, D435.width, 3)
    # Pixel centre (col 99, row 57) sits half a pixel left of and above the optical axis.
    expected = np.array([1.0, 0.5 / D435.fx, 0.5 / D435.fy])
    np.testing.assert_allclose(d[57, 99], expected / np.linalg.norm(expected), rtol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"width": 200.7}, TypeError, r"width \[px\] must be an integer ≥ 1"),
        ({"height": True}, TypeError, r"height \[px\] must be an integer ≥ 1"),
        ({"width": "200"}, TypeError, r"width \[px\] must be an integer ≥ 1"),
        ({"width": 0}, ValueError, r"width \[px\] must be an integer ≥ 1"),
        ({"hfov": float("nan")}, ValueError, r"hfov must be in \(0, π\)"),
        ({"vfov": "wide"}, TypeError, "vfov must be a real number"),
        ({"max_range": -1.0}, ValueError, "max_range must be a finite number > 0"),
        ({"max_range": float("nan")}, ValueError, "max_range must be a finite number > 0"),
        ({"max_range": float("inf")}, ValueError, "max_range must be a finite number > 0"),
    ],
)
def test_intrinsics_rejects_bad_values(kwargs, error, match):
    """Intrinsics validates every field (max_range and integer sizes were unchecked before)."""
    with pytest.raises(error, match=match):
        Intrinsics(**kwargs)


# ------------------------------------------------------------------------------------------------
# Terrain: chain, cost fields, generate / load_or_solve
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("d", "error", "match"),
    [
        (float("nan"), ValueError, r"d must lie in \[0, 1\] and be finite"),
        (np.array([0.5, np.inf]), ValueError, r"d must lie in \[0, 1\] and be finite"),
        (1.5, ValueError, r"d must lie in \[0, 1\]"),
        ("x", TypeError, "d must be a real number"),
        (None, TypeError, "d must be a real number"),
        (True, TypeError, "d must be a real number"),
    ],
)
def test_chain_at_difficulty_rejects_bad_d(d, error, match):
    """at_difficulty names d (a string gave 'could not convert string to float', None read as NaN)."""
    chain = Chain.from_points(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(error, match=match):
        chain.at_difficulty(d)


def test_chain_at_difficulty_empty_array():
    """An empty array of difficulties gives an empty (0, 2) result, not an error from .min()."""
    chain = Chain.from_points(np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert chain.at_difficulty(np.zeros(0)).shape == (0, 2)


@pytest.fixture(scope="module")
def flat_solution(numpy_backend):
    """φ on a flat 6 × 8 tile at 0.1 m with the goal at cell (6, 3) (w_c = 0: a = 1 everywhere)."""
    h = np.zeros((6, 8), np.float32)
    feasible = np.ones((6, 8), bool)
    cost, slope = cost_mod.cost_fields(h, feasible, resolution=0.1, w_c=0.0)
    goal = cost_mod.goal_mask_for((6, 8), (0.65, 0.35), resolution=0.1)
    phi = numpy_backend.eikonal(cost[None], slope[None], goal[None], resolution=0.1)[0]
    return phi, cost, slope


def test_trace_chain_accepts_valid_input(flat_solution):
    """The fixture's tile traces a straight chain from (0.15, 0.35) to the goal centre (0.65, 0.35)."""
    phi, cost, slope = flat_solution
    chain = trace_chain(phi, cost, slope, resolution=0.1, start_xy=(0.15, 0.35))
    np.testing.assert_allclose(chain.points[-1], [0.65, 0.35], atol=1e-6)
    assert chain.length == pytest.approx(0.5, abs=1e-5)


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        ({"samples": 2.5}, TypeError, "samples must be an integer ≥ 2"),
        ({"max_points": 0}, ValueError, "max_points"),
        ({"max_points": 2.5}, TypeError, "max_points"),
        ({"resolution": "0.1"}, TypeError, "resolution must be a real number"),
        ({"step": None}, TypeError, "step must be a real number"),
        ({"cost": "nan"}, ValueError, "cost must be ≥ 1"),
        ({"cost": "zero"}, ValueError, "cost must be ≥ 1"),
        ({"slope": "nan"}, ValueError, "slope must be finite"),
        ({"phi": "negative"}, ValueError, "phi must be ≥ 0"),
        ({"phi": "int"}, TypeError, "phi must be a float array"),
    ],
)
def test_trace_chain_rejects_bad_input(flat_solution, change, error, match):
    """trace_chain names the argument; before, NaN fields gave 'phi is not a converged solution',
    a negative or integer φ returned a one-point chain, and max_points = 0 a RuntimeError."""
    phi, cost, slope = (a.copy() for a in flat_solution)
    kwargs = {"resolution": 0.1, "start_xy": (0.15, 0.35)}
    value = next(iter(change.values()))
    key = next(iter(change))
    if key == "cost":
        cost[2, 2] = np.nan if value == "nan" else 0.0
    elif key == "slope":
        slope[2, 2, 0] = np.nan
    elif key == "phi":
        phi = -phi if value == "negative" else phi.astype(np.int64)
    else:
        kwargs[key] = value
    with pytest.raises(error, match=match):
        trace_chain(phi, cost, slope, **kwargs)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: cost_mod.untraversable(np.zeros((2, 3, 4))),
            ValueError,
            r"heights must have shape \(H, W\)",
        ),
        (lambda: cost_mod.untraversable(np.full((3, 4), np.nan)), ValueError, "heights must be finite"),
        (lambda: cost_mod.untraversable(np.zeros((3, 4), int)), TypeError, "heights must be a float array"),
        (
            lambda: cost_mod.feasible_mask(np.zeros((3, 4)), resolution="a"),
            TypeError,
            "resolution must be a real",
        ),
        (lambda: cost_mod.feasible_mask(np.zeros((3, 4)), resolution=0.1, radius=-1), ValueError, "radius"),
        (
            lambda: cost_mod.clearance(np.zeros((3, 4), int), resolution=0.1),
            TypeError,
            "feasible must be a bool",
        ),
        (
            lambda: cost_mod.cost_fields(np.zeros((3, 4)), np.ones((3, 3), bool), resolution=0.1),
            ValueError,
            r"feasible must have shape \(3, 4\)",
        ),
        (
            lambda: cost_mod.cost_fields(np.zeros((3, 4)), np.ones((3, 4), bool), resolution=0.1, w_h=np.nan),
            ValueError,
            "w_h must be a finite number ≥ 0",
        ),
        (lambda: cost_mod.goal_mask_for((3.5, 4), (0.1, 0.1), resolution=0.1), ValueError, "integers H, W"),
        (lambda: cost_mod.goal_mask_for((3, 4), (1.0, 0.1), resolution=0.1), ValueError, "outside the tile"),
        (lambda: cost_mod.goal_mask_for((3, 4), (0.1, 0.1, 0.0), resolution=0.1), ValueError, "goal_xy"),
    ],
)
def test_cost_functions_reject_bad_input(call, error, match):
    """The §3/§4 field functions name the bad argument and the expected shape/range."""
    with pytest.raises(error, match=match):
        call()


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda: generate("nope", 0), ValueError, "family must be one of"),
        (lambda: generate("islands", -1), ValueError, "seed must be ≥ 0"),
        (lambda: generate("islands", 1.5), TypeError, "seed must be an int"),
        (lambda: generate("islands", 0, resolution=0.3), ValueError, "must divide"),
        (lambda: load_or_solve("islands", 0, resolution=float("nan")), ValueError, "resolution"),
        (lambda: load_or_solve("nope", 0, resolution=0.1), ValueError, "family must be one of"),
    ],
)
def test_generate_and_load_or_solve_reject_bad_requests(call, error, match):
    """generate / load_or_solve reject a bad family, seed or resolution before any work."""
    with pytest.raises(error, match=match):
        call()


def test_solve_tile_rejects_non_tile():
    """solve_tile names its argument when given something other than a Tile."""
    from leap.terrain import solve_tile

    with pytest.raises(TypeError, match=r"must be a leap\.terrain\.Tile"):
        solve_tile(np.zeros((3, 3)))  # type: ignore[arg-type]
