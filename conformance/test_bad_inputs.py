"""Bad inputs: every public op, through every backend, raises TypeError/ValueError naming the argument.

Each case starts from valid arguments, breaks one, and expects the error message to contain the
argument's name (so a user knows what to fix). Torch-accepting backends are also given mixed
NumPy/torch arguments; NumPy-only backends are given a torch tensor.
"""

from __future__ import annotations

import numpy as np
import pytest

from leap import constants as C
from leap.api import Scene

f32 = np.float32
N, P, T, H, W = 2, 3, 1, 6, 8


def _raycast_args(backend) -> dict:
    heights = np.zeros((T, H, W), f32)
    return {
        "scene": backend.scene(heights, resolution=0.25),
        "tile": np.zeros(N, np.int32),
        "origins": np.full((N, 3), 0.5, f32),
        "rotations": np.tile(np.eye(3, dtype=f32), (N, 1, 1)),
        "directions": np.tile(np.array([[1.0, 0.0, 0.0]], f32), (P, 1)),
        "goals": np.zeros((N, 4), f32),
    }


def _eikonal_args() -> dict:
    return {
        "cost": np.ones((T, H, W), f32),
        "slope": np.zeros((T, H, W, 2), f32),
        "goal_mask": np.eye(H, W, dtype=bool)[None],
        "resolution": 0.1,
    }


def _state(backend):
    state = backend.belief_init(N, C.FINE)
    backend.belief_reset(state, np.ones(N, bool), np.zeros((N, 2), f32))
    return state


def _update_args() -> dict:
    return {
        "agent_xy": np.zeros((N, 2), f32),
        "points": np.zeros((N, P, 3), f32),
        "point_mask": np.ones((N, P), bool),
        "goal_points": np.zeros((N, 1, 3), f32),
        "goal_mask": np.ones((N, 1), bool),
    }


def _view_args() -> dict:
    return {"agent_xy": np.zeros((N, 2), f32), "yaw": np.zeros(N, f32), "foot_z": np.zeros(N, f32)}


def _nan_at(shape, dtype=f32, value=np.nan):
    a = np.zeros(shape, dtype)
    a.flat[0] = value
    return a


# (case id, op, argument named in the message, replacement arguments)
CASES = [
    # scene
    ("scene-ndim", "scene", "heights", {"heights": np.zeros((H, W), f32)}),
    ("scene-dtype", "scene", "heights", {"heights": np.zeros((T, H, W), np.float64)}),
    ("scene-nan", "scene", "heights", {"heights": _nan_at((T, H, W))}),
    ("scene-empty", "scene", "heights", {"heights": np.zeros((T, 0, W), f32)}),
    ("scene-list", "scene", "heights", {"heights": [[[0.0]]]}),
    ("scene-resolution", "scene", "resolution", {"resolution": 0.0}),
    # raycast
    ("ray-scene", "raycast", "scene", {"scene": "not a scene"}),
    ("ray-tile-dtype", "raycast", "tile", {"tile": np.zeros(N, np.float32)}),
    ("ray-tile-range", "raycast", "tile", {"tile": np.array([0, 1], np.int64)}),
    ("ray-tile-negative", "raycast", "tile", {"tile": np.array([0, -1], np.int32)}),
    ("ray-origins-shape", "raycast", "origins", {"origins": np.zeros((N, 2), f32)}),
    ("ray-origins-inf", "raycast", "origins", {"origins": _nan_at((N, 3), value=np.inf)}),
    ("ray-rotations-shape", "raycast", "rotations", {"rotations": np.zeros((N + 1, 3, 3), f32)}),
    (
        "ray-rotations-scaled",
        "raycast",
        "rotations",
        {"rotations": np.tile(2 * np.eye(3, dtype=f32), (N, 1, 1))},
    ),
    ("ray-rotations-zero", "raycast", "rotations", {"rotations": np.zeros((N, 3, 3), f32)}),
    (
        "ray-rotations-reflection",
        "raycast",
        "rotations",
        {"rotations": np.tile(np.diag(np.array([1, 1, -1], f32)), (N, 1, 1))},
    ),
    ("ray-directions-unit", "raycast", "directions", {"directions": np.full((P, 3), 0.5, f32)}),
    ("ray-directions-dtype", "raycast", "directions", {"directions": np.ones((P, 3), np.float16)}),
    ("ray-goals-radius", "raycast", "goals", {"goals": np.array([[0, 0, 0, -1.0]] * N, f32)}),
    ("ray-goals-nan", "raycast", "goals", {"goals": _nan_at((N, 4))}),
    ("ray-max-range", "raycast", "max_range", {"max_range": -1.0}),
    ("ray-max-range-inf", "raycast", "max_range", {"max_range": float("inf")}),
    ("ray-out-shape", "raycast", "out", {"out": (np.zeros((N, P + 1), f32), np.zeros((N, P + 1), bool))}),
    ("ray-out-dtype", "raycast", "goal_hit", {"out": (np.zeros((N, P), f32), np.zeros((N, P), np.uint8))}),
    # eikonal
    ("eik-cost-low", "eikonal_solve", "cost", {"cost": np.full((T, H, W), 0.5, f32)}),
    ("eik-cost-nan", "eikonal_solve", "cost", {"cost": _nan_at((T, H, W))}),
    ("eik-cost-sentinel", "eikonal_solve", "cost", {"cost": np.full((T, H, W), C.EIKONAL_SENTINEL, f32)}),
    ("eik-plain-cost-sentinel", "eikonal", "cost", {"cost": _nan_at((T, H, W), value=2e9) + 1}),
    ("eik-cost-dtype", "eikonal_solve", "cost", {"cost": np.ones((T, H, W), np.float64)}),
    ("eik-slope-shape", "eikonal_solve", "slope", {"slope": np.zeros((T, H, W), f32)}),
    ("eik-slope-inf", "eikonal_solve", "slope", {"slope": _nan_at((T, H, W, 2), value=np.inf)}),
    ("eik-goal-dtype", "eikonal_solve", "goal_mask", {"goal_mask": np.ones((T, H, W), np.uint8)}),
    ("eik-goal-shape", "eikonal_solve", "goal_mask", {"goal_mask": np.ones((T, H, W + 1), bool)}),
    ("eik-resolution", "eikonal_solve", "resolution", {"resolution": -0.1}),
    ("eik-samples", "eikonal_solve", "samples", {"samples": 1}),
    ("eik-tol", "eikonal_solve", "tol", {"tol": 0.0}),
    ("eik-max-sweeps", "eikonal_solve", "max_sweeps", {"max_sweeps": 0}),
    ("eik-plain-cost", "eikonal", "cost", {"cost": np.full((T, H, W), 0.5, f32)}),
    # belief
    ("init-num-envs", "belief_init", "num_envs", {"num_envs": -1}),
    ("init-scale", "belief_init", "scale", {"scale": 0.1}),
    ("reset-state", "belief_reset", "state", {"state": object()}),
    ("reset-mask", "belief_reset", "mask", {"mask": np.ones(N, np.int64)}),
    ("reset-agent", "belief_reset", "agent_xy", {"agent_xy": np.zeros((N + 1, 2), f32)}),
    ("update-agent-nan", "belief_update", "agent_xy", {"agent_xy": _nan_at((N, 2))}),
    ("update-points-shape", "belief_update", "points", {"points": np.zeros((N, P, 2), f32)}),
    ("update-points-nan", "belief_update", "points", {"points": _nan_at((N, P, 3))}),
    ("update-point-mask", "belief_update", "point_mask", {"point_mask": np.ones((N, P + 1), bool)}),
    ("update-goal-points", "belief_update", "goal_points", {"goal_points": np.zeros((N, 1, 3), np.float64)}),
    ("update-goal-mask", "belief_update", "goal_mask", {"goal_mask": np.ones((N, 2), bool)}),
    ("view-yaw", "belief_view", "yaw", {"yaw": np.zeros((N, 1), f32)}),
    ("view-foot", "belief_view", "foot_z", {"foot_z": _nan_at((N,), value=np.inf)}),
    ("view-agent-dtype", "belief_view", "agent_xy", {"agent_xy": np.zeros((N, 2), np.int32)}),
    ("view-out", "belief_view", "out", {"out": np.zeros((N, 5, 16, 16), f32)}),
]


def _call(backend, op: str, bad: dict):
    if op == "scene":
        args = {"heights": np.zeros((T, H, W), f32), "resolution": 0.25} | bad
        return backend.scene(args.pop("heights"), **args)
    if op == "raycast":
        args = _raycast_args(backend) | bad
        return backend.raycast(
            args.pop("scene"),
            args.pop("tile"),
            args.pop("origins"),
            args.pop("rotations"),
            args.pop("directions"),
            args.pop("goals"),
            **args,
        )
    if op in ("eikonal_solve", "eikonal"):
        args = _eikonal_args() | bad
        return getattr(backend, op)(args.pop("cost"), args.pop("slope"), args.pop("goal_mask"), **args)
    if op == "belief_init":
        args = {"num_envs": N, "scale": C.FINE} | bad
        return backend.belief_init(args["num_envs"], args["scale"])
    if op == "belief_reset":
        args = {"state": _state(backend), "mask": np.ones(N, bool), "agent_xy": np.zeros((N, 2), f32)} | bad
        return backend.belief_reset(args["state"], args["mask"], args["agent_xy"])
    if op == "belief_update":
        return backend.belief_update(_state(backend), **(_update_args() | bad))
    if op == "belief_view":
        return backend.belief_view(_state(backend), **(_view_args() | bad))
    raise AssertionError(op)


@pytest.mark.parametrize(("op", "argument", "bad"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_argument_is_named(backend, op, argument, bad):
    """The op raises TypeError or ValueError, and the message names the offending argument."""
    with pytest.raises((TypeError, ValueError)) as info:
        _call(backend, op, bad)
    assert argument in str(info.value), f"{op}: the error should name {argument!r}, got: {info.value}"


def test_scene_of_another_backend_is_refused(backend):
    """A Scene built by another backend cannot be cast against (it holds that backend's maps)."""
    foreign = Scene(heights=np.zeros((T, H, W), f32), resolution=0.25, backend="some_other_backend")
    with pytest.raises(TypeError, match="scene"):
        _call(backend, "raycast", {"scene": foreign})


def test_array_kinds(backend):
    """Torch backends refuse mixed NumPy/torch arguments; NumPy-only backends refuse torch tensors."""
    import torch

    xy = torch.zeros((N, 2), dtype=torch.float32)
    if backend.accepts_torch:
        state = _state(backend)  # NumPy state, torch agent_xy: mixed
        with pytest.raises(ValueError, match="agent_xy"):
            backend.belief_reset(state, np.ones(N, bool), xy)
        with pytest.raises(ValueError, match="slope"):
            backend.eikonal_solve(
                torch.ones((T, H, W)),
                np.zeros((T, H, W, 2), f32),
                torch.ones((T, H, W), dtype=torch.bool),
                resolution=0.1,
            )
    else:
        with pytest.raises(TypeError, match="NumPy"):
            backend.scene(torch.zeros((T, H, W)), resolution=0.25)
        with pytest.raises(TypeError, match="NumPy"):
            backend.belief_init(N, C.FINE, like=xy)
