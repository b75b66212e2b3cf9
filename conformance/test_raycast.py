"""Raycast conformance (§7): every backend against the float64 NumPy reference.

A ray is *ambiguous* when the reference, cast again with the ray's origin moved by δ (the
('raycast', 'grazing') entry) along ±x, ±y, ±z or ±the ray, gives the candidate's answer — the ray
grazes a column edge, a column top or the range clip — or, for the goal bit, when the sphere and
the terrain are met at the same range within the range tolerance. Ambiguous rays may differ, at
most ``max_fraction`` of them; any other difference fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conformance import harness, inputs
from conformance.harness import assert_matches, check_kind, mismatches, to_device, to_numpy
from conformance.tolerances import tolerance
from leap.camera import Intrinsics

RES = 0.1
"""Cell size of the random tiles [m]: 64 × 48 cells = 6.4 × 4.8 m."""
SMALL_CAMERA = Intrinsics(width=24, height=16)
"""A small D435-like image (87° × 58°): 384 rays per camera."""
MAX_RANGE = 10.0


def cast(backend, device, heights, resolution, cam, directions, max_range=MAX_RANGE, out=None):
    """Build a scene and cast with ``backend`` on ``device`` inputs; check the output kinds; return NumPy."""
    scene = backend.scene(to_device(heights, device), resolution=resolution)
    args = [to_device(cam[k], device) for k in ("tile", "origins", "rotations")]
    dirs, goals = to_device(directions, device), to_device(cam["goals"], device)
    if out is not None:
        out = tuple(to_device(o, device) for o in out)
    ranges, hit = backend.raycast(scene, *args, dirs, goals, max_range=max_range, out=out)
    shape = (len(cam["tile"]), len(directions))
    check_kind("ranges", ranges, device, dtype="float32", shape=shape)
    check_kind("goal_hit", hit, device, dtype="bool", shape=shape)
    if out is not None:
        assert ranges is out[0] and hit is out[1], "raycast(out=...) must return the given buffers"
    return to_numpy(ranges), to_numpy(hit)


def _sphere_entry(o: np.ndarray, d: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Smallest t ≥ 0 with |o + t·d − c| ≤ ρ (0 inside), +inf if none or ρ = 0; float64, shape (M,)."""
    oc = o - goal[:, :3]
    b = np.einsum("mi,mi->m", d, oc)
    c = np.einsum("mi,mi->m", oc, oc) - goal[:, 3] ** 2
    disc = b * b - np.einsum("mi,mi->m", d, d) * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = c / (-b + np.sqrt(np.maximum(disc, 0.0)))
    t = np.where(c <= 0, 0.0, np.where((b < 0) & (disc >= 0), t, np.inf))
    return np.where(goal[:, 3] > 0, t, np.inf)


def _frame(d: np.ndarray) -> np.ndarray:
    """A rotation whose first column is the unit vector d (so R @ (1, 0, 0) = d), float64."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, d)
    u /= np.linalg.norm(u)
    return np.stack([d, u, np.cross(d, u)], axis=1)


def ambiguous_rays(reference, heights, resolution, cam, directions, max_range, cand, ref, *, limit=256):
    """Which differing rays are ambiguous (see the module docstring), shape (N, P), bool.

    Args:
        reference: The NumPy backend.
        heights, resolution, cam, directions, max_range: The inputs of the cast.
        cand: Candidate ``(ranges, goal_hit)``, NumPy.
        ref: Reference ``(ranges, goal_hit)``, NumPy.
        limit: At most this many differing rays are examined (the rest count as unexplained).
    """
    bad_r = mismatches("raycast", "ranges", cand[0], ref[0])
    bad_g = cand[1] != ref[1]
    idx = np.argwhere(bad_r | bad_g)[:limit]
    result = np.zeros(bad_r.shape, bool)
    if not len(idx):
        return result
    grazing = tolerance("raycast", "grazing")
    n, p = idx[:, 0], idx[:, 1]
    o = cam["origins"][n].astype(np.float64)
    d = np.einsum("mij,mj->mi", cam["rotations"][n].astype(np.float64), directions[p].astype(np.float64))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_ref, t_cand = ref[0][n, p].astype(np.float64), cand[0][n, p].astype(np.float64)
    t_scale = np.where(np.isfinite(t_ref), t_ref, np.where(np.isfinite(t_cand), t_cand, max_range))
    delta = grazing.atol + grazing.rtol * (np.abs(o).max(axis=1) + t_scale)
    units = [np.zeros(3), *(s * e for e in np.eye(3) for s in (1, -1))]
    variants = np.stack([np.broadcast_to(u, o.shape) for u in units] + [d, -d], axis=1)  # (M, 9, 3)
    m, k = variants.shape[:2]
    origins = (o[:, None, :] + delta[:, None, None] * variants).reshape(m * k, 3)
    frames = np.repeat(np.stack([_frame(v) for v in d]), k, axis=0)
    sub = {
        "tile": np.repeat(cam["tile"][n], k),
        "origins": origins.astype(np.float32),
        "rotations": frames.astype(np.float32),
        "goals": np.repeat(cam["goals"][n], k, axis=0),
    }
    scene = reference.scene(heights, resolution=resolution)
    vr, vg = reference.raycast(
        scene,
        sub["tile"],
        sub["origins"],
        sub["rotations"],
        np.array([[1.0, 0.0, 0.0]], np.float32),
        sub["goals"],
        max_range=max_range,
    )
    vr, vg = vr.reshape(m, k), vg.reshape(m, k)
    range_ok = (
        ~mismatches("raycast", "ranges", np.repeat(t_cand[:, None], k, 1).astype(np.float32), vr)
    ).any(1)
    tol_r = tolerance("raycast", "ranges")
    t_s = _sphere_entry(o, d, cam["goals"][n].astype(np.float64))
    with np.errstate(invalid="ignore"):
        tie = np.abs(t_s - t_ref) <= tol_r.atol + tol_r.rtol * np.abs(t_ref)
    goal_ok = (vg == cand[1][n, p][:, None]).any(1) | tie
    result[n, p] = (~bad_r[n, p] | range_ok) & (~bad_g[n, p] | goal_ok)
    return result


def compare(
    reference,
    heights,
    resolution,
    cam,
    directions,
    cand,
    ref,
    *,
    max_range=MAX_RANGE,
    output_suffix="",
    context="",
):
    amb = ambiguous_rays(reference, heights, resolution, cam, directions, max_range, cand, ref)
    assert_matches("raycast", "ranges" + output_suffix, cand[0], ref[0], ambiguous=amb, context=context)
    assert_matches("raycast", "goal_hit" + output_suffix, cand[1], ref[1], ambiguous=amb, context=context)


# ------------------------------------------------------------------------------------------------
# Random scenes
# ------------------------------------------------------------------------------------------------
def _reference_cast(reference, heights, cam, dirs, *, max_range=MAX_RANGE):
    """The reference's (ranges, goal_hit) for a camera dict of :func:`inputs.cameras`."""
    return reference.raycast(
        reference.scene(heights, resolution=RES),
        cam["tile"],
        cam["origins"],
        cam["rotations"],
        dirs,
        cam["goals"],
        max_range=max_range,
    )


def _random_case(key: str, *, attempts: int = 50):
    """A random scene in which the reference sees terrain and at least one goal sphere.

    Two cameras are aimed at their goal spheres so that goal bits are exercised; a block can still
    hide both spheres (seen with one seed in ~60), so the draw is repeated (same generator, so
    still determined by the session seed) until the reference reports a hit and a goal bit.
    """
    from leap.backends.numpy import NumpyBackend

    rng = harness.rng_for("raycast", key)
    ref = NumpyBackend()
    dirs = SMALL_CAMERA.directions()
    for _ in range(attempts):
        heights = inputs.blocky_heights(rng, 3, 48, 64)
        cam = inputs.cameras(rng, heights, RES, 6, outside=1, no_goal=1)
        for n in (1, 2):
            v = cam["goals"][n, :3].astype(np.float64) - cam["origins"][n]
            v /= np.linalg.norm(v)
            cam["rotations"][n] = _frame(v).astype(np.float32)
        ranges, goal_hit = _reference_cast(ref, heights, cam, dirs)
        if np.isfinite(ranges).any() and goal_hit.any():
            return heights, cam
    raise AssertionError(f"no random raycast scene with hits and goal hits in {attempts} draws")


@pytest.mark.parametrize("case", ["a", "b"])
def test_random_scenes(backend, device, reference, case):
    """Random blocky tiles, cameras (one outside the tile) and goal spheres: ranges and goal bits match."""
    heights, cam = harness.cached(("raycast-inputs", case), lambda: _random_case(case))
    dirs = SMALL_CAMERA.directions()
    ref = harness.cached(("raycast-ref", case), lambda: _reference_cast(reference, heights, cam, dirs))
    cand = cast(backend, device, heights, RES, cam, dirs)
    assert np.isfinite(ref[0]).any() and ref[1].any(), "the random scene should produce hits and goal hits"
    compare(reference, heights, RES, cam, dirs, cand, ref, context=f"case {case}")


def test_short_max_range_and_out(backend, device, reference):
    """A 1.5 m range clip, written into preallocated out= buffers, matches the reference."""
    heights, cam = harness.cached(("raycast-inputs", "a"), lambda: _random_case("a"))
    dirs = SMALL_CAMERA.directions()
    ref = _reference_cast(reference, heights, cam, dirs, max_range=1.5)
    shape = (len(cam["tile"]), len(dirs))
    out = (np.full(shape, np.nan, np.float32), np.zeros(shape, bool))
    cand = cast(backend, device, heights, RES, cam, dirs, max_range=1.5, out=out)
    assert not np.isnan(cand[0]).any()
    compare(reference, heights, RES, cam, dirs, cand, ref, max_range=1.5, context="max_range 1.5")


# ------------------------------------------------------------------------------------------------
# Hand-made edge cases. Dyadic numbers (r = 0.25 m, heights on a 0.25 m grid) keep float32 exact.
# ------------------------------------------------------------------------------------------------
R_EDGE = 0.25
"""Cell size of the hand-made tile [m]."""


def _edge_tile() -> np.ndarray:
    """A 10 × 8-cell tile (2.5 × 2 m): ground 0, a 1 m column block, a 0.5 m wall, a −1 m pit."""
    h = np.zeros((1, 8, 10), np.float32)
    h[0, 2:4, 4:6] = 1.0  # column block, x ∈ [1, 1.5], y ∈ [0.5, 1]
    h[0, :, 8] = 0.5  # wall along y at x ∈ [2, 2.25]
    h[0, 6, 1:3] = -1.0  # pit at y ∈ [1.5, 1.75], x ∈ [0.25, 0.75]
    return h


# Exact rotations (columns: where the camera's x, y, z axes point in the world).
_YAW = {
    0: [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    90: [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
    180: [[-1, 0, 0], [0, -1, 0], [0, 0, 1]],
    270: [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
}
_DOWN = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # camera x → world −z
_UP = [[0, 0, -1], [0, 1, 0], [1, 0, 0]]  # camera x → world +z

# (origin, rotation, expected range): horizontal, vertical, inside and outside cases, by hand.
_STRICT_RAYS = [
    ((0.375, 0.625, 0.375), _YAW[0], 1.0 - 0.375),  # +x into the column block's wall at x = 1
    ((1.875, 0.625, 0.375), _YAW[180], 1.875 - 1.5),  # −x into the block's far wall at x = 1.5
    ((1.125, 0.125, 0.625), _YAW[90], 0.5 - 0.125),  # +y into the block at y = 0.5
    ((1.125, 1.875, 0.625), _YAW[270], 1.875 - 1.0),  # −y into the block at y = 1
    ((0.375, 1.125, 0.375), _YAW[0], 2.0 - 0.375),  # +x over the ground into the wall at x = 2
    ((0.375, 1.125, 0.625), _YAW[0], math.inf),  # +x above the wall (0.5 m): off the tile
    ((1.125, 0.625, 3.0), _DOWN, 2.0),  # straight down onto the block's top
    ((0.375, 1.625, 3.0), _DOWN, 4.0),  # straight down into the pit
    ((0.125, 0.125, 3.0), _UP, math.inf),  # straight up: nothing
    ((1.125, 0.625, 0.5), _YAW[0], 0.0),  # origin inside a column
    ((1.125, 0.625, 1.0), _UP, 0.0),  # origin exactly on a top: S is closed (§1)
    ((-1.0, 1.125, 0.25), _YAW[0], 3.0),  # outside the tile, looking in: wall at x = 2
    ((-1.0, 1.125, 0.25), _YAW[180], math.inf),  # outside the tile, looking away
    ((1.125, -0.5, 0.375), _YAW[90], 1.0),  # outside (y < 0), looking in: block at y = 0.5
    ((3.0, 1.125, 0.375), _YAW[180], 3.0 - 2.25),  # beyond x = W·r, looking in: the wall's back
]


def test_axis_parallel_vertical_inside_outside(backend, device, reference):
    """Axis-parallel, vertical, inside-a-column and outside-the-tile rays: exact, and equal to the hand values."""
    heights = _edge_tile()
    cam = {
        "tile": np.zeros(len(_STRICT_RAYS), np.int32),
        "origins": np.array([o for o, _, _ in _STRICT_RAYS], np.float32),
        "rotations": np.array([rot for _, rot, _ in _STRICT_RAYS], np.float32),
        "goals": np.zeros((len(_STRICT_RAYS), 4), np.float32),
    }
    dirs = np.array([[1.0, 0.0, 0.0]], np.float32)
    expected = np.array([[t] for _, _, t in _STRICT_RAYS], np.float32)
    ref = reference.raycast(
        reference.scene(heights, resolution=R_EDGE),
        cam["tile"],
        cam["origins"],
        cam["rotations"],
        dirs,
        cam["goals"],
        max_range=MAX_RANGE,
    )
    np.testing.assert_array_equal(ref[0], expected, err_msg="the reference disagrees with the hand values")
    cand = cast(backend, device, heights, R_EDGE, cam, dirs)
    assert_matches("raycast", "ranges", cand[0], expected, context="hand-made rays")
    assert_matches("raycast", "goal_hit", cand[1], ref[1], context="hand-made rays")


def test_rays_along_cell_edges(backend, device, reference):
    """Rays exactly along grid lines and through grid corners: every difference must be a grazing one."""
    heights = _edge_tile()
    s = 1 / math.sqrt(2)
    cases = [  # (origin, world direction)
        ((1.0, 0.125, 0.5), (0.0, 1.0, 0.0)),  # along x = 1, the block's west face
        ((0.25, 0.5, 0.5), (1.0, 0.0, 0.0)),  # along y = 0.5, the block's south face
        ((0.5, 0.0, 0.5), (s, s, 0.0)),  # diagonal through grid corners into the block corner
        ((1.0, 0.5, 2.0), (0.0, 0.0, -1.0)),  # straight down onto the block's corner
        ((0.25, 0.625, 1.0), (1.0, 0.0, 0.0)),  # level with the block's top, skimming it
        ((2.0, 0.125, 1.0), (0.0, 0.0, -1.0)),  # down the wall's face
    ]
    cam = {
        "tile": np.zeros(len(cases), np.int32),
        "origins": np.array([o for o, _ in cases], np.float32),
        "rotations": np.array([_frame(np.array(d)) for _, d in cases], np.float32),
        "goals": np.zeros((len(cases), 4), np.float32),
    }
    dirs = np.array([[1.0, 0.0, 0.0]], np.float32)
    ref = reference.raycast(
        reference.scene(heights, resolution=R_EDGE),
        cam["tile"],
        cam["origins"],
        cam["rotations"],
        dirs,
        cam["goals"],
        max_range=MAX_RANGE,
    )
    cand = cast(backend, device, heights, R_EDGE, cam, dirs)
    compare(reference, heights, R_EDGE, cam, dirs, cand, ref, output_suffix="_on_edges", context="edge rays")


def test_goal_sphere_in_front_behind_and_none(backend, device, reference):
    """The goal bit: set in front of the terrain, not behind it, not behind the camera, beyond range, or at radius 0."""
    heights = _edge_tile()
    o = (0.375, 1.125, 0.375)  # looking +x at the wall at x = 2 (t = 1.625)
    goals = [
        ((1.125, 1.125, 0.375, 0.5), True),  # in front of the wall
        ((3.5, 1.125, 0.375, 0.5), False),  # behind the wall
        ((-1.0, 1.125, 0.375, 0.5), False),  # behind the camera
        ((1.125, 1.125, 0.375, 0.0), False),  # radius 0: no sphere
    ]
    cam = {
        "tile": np.zeros(len(goals), np.int32),
        "origins": np.array([o] * len(goals), np.float32),
        "rotations": np.array([_YAW[0]] * len(goals), np.float32),
        "goals": np.array([g for g, _ in goals], np.float32),
    }
    dirs = Intrinsics(width=5, height=3).directions()  # ray 7 is exactly the optical axis
    ref = reference.raycast(
        reference.scene(heights, resolution=R_EDGE),
        cam["tile"],
        cam["origins"],
        cam["rotations"],
        dirs,
        cam["goals"],
        max_range=MAX_RANGE,
    )
    np.testing.assert_array_equal(ref[1][:, 7], [want for _, want in goals])
    cand = cast(backend, device, heights, R_EDGE, cam, dirs)
    assert_matches("raycast", "ranges", cand[0], ref[0], context="goal cases")
    assert_matches("raycast", "goal_hit", cand[1], ref[1], context="goal cases")
    # Beyond the range clip the sphere is not seen, even with no terrain in the way.
    cam_up = {
        **cam,
        "origins": np.array([(0.375, 1.125, 3.0)], np.float32),
        "tile": np.zeros(1, np.int32),
        "rotations": np.array([_YAW[0]], np.float32),
        "goals": np.array([(1.875, 1.125, 3.0, 0.5)], np.float32),
    }
    for max_range, want in ((0.5, False), (0.9, False), (1.1, True)):  # the sphere is entered at t = 1
        cand = cast(backend, device, heights, R_EDGE, cam_up, dirs, max_range=max_range)
        assert bool(cand[1][0, 7]) == want, f"goal bit at max_range {max_range}: expected {want}"


@pytest.mark.parametrize(("n", "p"), [(0, 5), (3, 0), (0, 0)])
def test_empty_batches(backend, device, n, p):
    """N = 0 environments or P = 0 rays are valid and give empty (N, P) outputs."""
    heights = _edge_tile()
    cam = {
        "tile": np.zeros(n, np.int32),
        "origins": np.zeros((n, 3), np.float32),
        "rotations": np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)),
        "goals": np.zeros((n, 4), np.float32),
    }
    dirs = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (p, 1))
    cast(backend, device, heights, R_EDGE, cam, dirs)
