"""The five terrain families (§2): determinism, shapes, and each family's defining property.

Anything that solves φ runs at r = 0.1 m. The hidden-feature checks raycast a D435 at the spawn
(0.4 m up, tilt 0, pan 0, heading to the goal) with the NumPy raycaster, and pair every "hidden
from afar" check with a control showing that the same check does see the feature up close.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from terrain_helpers import deck_hits, gaze, line_cells, pit_looks

from leap import constants as C
from leap.terrain import cost
from leap.terrain.families import FAMILY_SPECS, GENERATOR_VERSION, generate
from leap.terrain.primitives import Rect
from leap.terrain.solve import solve_tiles
from leap.terrain.tile import Tile

FAMILIES = list(C.FAMILIES)
HELDOUT = [C.HELDOUT_SEED_OFFSET + k for k in (0, 7)]


# -- determinism and shape ----------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_gives_identical_bytes(family):
    """Two calls with the same (family, seed) give bit-identical heights and identical metadata."""
    a, b = generate(family, 3, resolution=0.1), generate(family, 3, resolution=0.1)
    assert a.heights.tobytes() == b.heights.tobytes()
    assert (a.spawn_xy, a.spawn_yaw, a.goal_xy, a.goal_z) == (b.spawn_xy, b.spawn_yaw, b.goal_xy, b.goal_z)
    assert a.features == b.features


@pytest.mark.parametrize("family", FAMILIES)
def test_different_seeds_differ(family):
    """Different seeds (training and held-out) give different layouts."""
    tiles = [generate(family, s, resolution=0.1) for s in (0, 1, *HELDOUT)]
    for i in range(len(tiles)):
        for j in range(i):
            assert not np.array_equal(tiles[i].heights, tiles[j].heights)
            assert tiles[i].spawn_xy != tiles[j].spawn_xy


# Seed 0 at generator version 1: pins the random stream (SeedSequence(seed, spawn_key=(crc32(family),
# attempt))) so a change in the layout code or in NumPy's generators is caught. Bump
# GENERATOR_VERSION (which invalidates the tile cache) and these values together.
GOLDEN_SEED0 = {
    "islands": (12.937571, 4.593217, 2.946149, 6.335557, 1.094593),
    "crests": (14.858419, 7.524328, 1.90487, 4.031794, 2.445593),
    "pillars": (1.018687, 3.605952, 14.576114, 7.239977, 0.903448),
    "bridges": (12.551418, 4.500253, 3.239432, 4.068684, 1.001623),
    "decoys": (8.213672, 4.440677, 13.865287, 3.121199, 1.395489),
}


@pytest.mark.parametrize("family", FAMILIES)
def test_seed0_golden_spawn_and_goal(family):
    """Spawn, goal and marker height of seed 0 match the pinned values (same stream on every machine)."""
    assert GENERATOR_VERSION == 1
    t = generate(family, 0, resolution=0.1)
    np.testing.assert_allclose((*t.spawn_xy, *t.goal_xy, t.goal_z), GOLDEN_SEED0[family], atol=1e-6)


@pytest.mark.parametrize("family", FAMILIES)
def test_full_resolution_shape_and_dtype(family):
    """At r = 0.025 m a tile is (400, 640) float32, finite, with spawn and goal inside it."""
    t = generate(family, 0)
    assert t.resolution == C.TILE_RESOLUTION
    assert t.heights.shape == (400, 640) and t.heights.dtype == np.float32
    assert np.isfinite(t.heights).all()
    assert t.extent == (16.0, 10.0)
    for x, y in (t.spawn_xy, t.goal_xy):
        assert 0 < x < 16 and 0 < y < 10
    assert math.hypot(t.goal_xy[0] - t.spawn_xy[0], t.goal_xy[1] - t.spawn_xy[1]) > 5.0  # far apart
    assert t.goal_z - float(t.height_at(t.goal_xy)) > C.GOAL_RADIUS  # the marker floats above the ground
    assert t.family == family and t.seed == 0


@pytest.mark.parametrize("family", FAMILIES)
def test_layout_is_resolution_independent(family):
    """The same seed gives the same layout at every resolution: r sampled at the centres of r/3."""
    coarse, fine = generate(family, 5, resolution=0.2), generate(family, 5, resolution=0.2 / 3)
    assert (coarse.spawn_xy, coarse.goal_xy, coarse.goal_z) == (fine.spawn_xy, fine.goal_xy, fine.goal_z)
    assert coarse.features == fine.features
    np.testing.assert_allclose(coarse.heights, fine.heights[1::3, 1::3], atol=1e-6)


def test_training_and_heldout_seeds_are_disjoint():
    """Held-out seeds HELDOUT_SEED_OFFSET + k never collide with training seeds 0..99, nor their tiles."""
    heldout = {C.HELDOUT_SEED_OFFSET + k for k in range(100)}
    assert set(C.TRAIN_SEEDS).isdisjoint(heldout) and len(C.TRAIN_SEEDS) == 100
    for family in FAMILIES:
        a, b = (
            generate(family, 7, resolution=0.1),
            generate(family, C.HELDOUT_SEED_OFFSET + 7, resolution=0.1),
        )
        assert not np.array_equal(a.heights, b.heights)


# -- bad input ----------------------------------------------------------------------------------
def test_bad_family_lists_the_families():
    """An unknown family is refused with the list of families."""
    with pytest.raises(ValueError, match="islands, crests, pillars, bridges, decoys"):
        generate("canyons", 0)


@pytest.mark.parametrize(
    ("seed", "err"), [(-1, ValueError), (1.5, TypeError), (True, TypeError), ("3", TypeError)]
)
def test_bad_seed(seed, err):
    """Seeds must be non-negative ints (bools and floats are refused)."""
    with pytest.raises(err, match="seed"):
        generate("islands", seed)


@pytest.mark.parametrize("resolution", [0.0, -0.1, float("nan"), 0.03, 0.7, "0.1"])
def test_bad_resolution(resolution):
    """Resolutions must be in (0, 0.5] m and divide the 16 × 10 m tile into whole cells."""
    with pytest.raises((ValueError, TypeError), match="resolution"):
        generate("islands", 0, resolution=resolution)


# -- φ(x0*) finite and the chain ----------------------------------------------------------------
@pytest.fixture(scope="module")
def solved():
    """All five families (seed 0 and one held-out seed) solved in one batch at r = 0.1 m."""
    tiles = [generate(f, s, resolution=0.1) for f in FAMILIES for s in (0, HELDOUT[1])]
    return {(s.tile.family, s.tile.seed): s for s in solve_tiles(tiles, backend="numpy")}


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", [0, HELDOUT[1]])
def test_goal_reachable_and_chain_reaches_it(solved, family, seed):
    """φ(x0*) is finite and ≥ the straight-line distance; the chain runs from x0* into the goal cell."""
    s = solved[(family, seed)]
    t = s.tile
    direct = math.hypot(t.goal_xy[0] - t.spawn_xy[0], t.goal_xy[1] - t.spawn_xy[1])
    assert np.isfinite(s.phi_spawn) and s.phi_spawn >= direct - 2 * t.resolution
    np.testing.assert_allclose(s.chain.points[0], t.spawn_xy, atol=1e-5)
    assert s.phi_at(s.chain.points[-1]) == 0.0
    assert s.chain.length >= direct - 2 * t.resolution
    ix, iy = t.cell_of(s.chain.points)
    assert np.isfinite(s.phi[iy, ix]).all()  # the chain never leaves the reachable, feasible region


# -- the straight line spawn → goal is infeasible -------------------------------------------------
@pytest.mark.parametrize("family", [f for f in FAMILIES if FAMILY_SPECS[f].line_blocked])
@pytest.mark.parametrize("seed", [0, 1, 2, 3, *HELDOUT])
def test_straight_line_crosses_infeasible_cells(family, seed):
    """Where the family says so, the straight line from x0* to the goal crosses infeasible cells (§2)."""
    t = generate(family, seed, resolution=0.1)
    feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
    ix, iy = line_cells(t, t.spawn_xy, t.goal_xy)
    assert feasible[iy[0], ix[0]] and feasible[iy[-1], ix[-1]]
    assert not feasible[iy, ix].all()


def test_straight_line_blocked_at_full_resolution():
    """The line property also holds on the native 0.025 m grid (one seed per family)."""
    for family in (f for f in FAMILIES if FAMILY_SPECS[f].line_blocked):
        t = generate(family, 0)
        feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
        ix, iy = line_cells(t, t.spawn_xy, t.goal_xy)
        assert not feasible[iy, ix].all(), family


# -- decisive features hidden from a level gaze --------------------------------------------------
HIDDEN_CASES = [(f, s) for f in FAMILIES if FAMILY_SPECS[f].hidden for s in (0, 1, 2, *HELDOUT)]


@pytest.mark.parametrize(("family", "seed"), HIDDEN_CASES)
def test_decisive_feature_hidden_from_level_gaze(family, seed):
    """No ray of a level gaze at x0* (heading to the goal) lands on a hidden deck or looks into a hidden pit."""
    spec = FAMILY_SPECS[family]
    t = generate(family, seed, resolution=0.1)
    g = gaze(t)
    assert len(g.points) > 5000  # the camera does see the terrain
    for name in spec.hidden_decks:
        assert deck_hits(t, name, g) == 0, name
    for name in spec.hidden_pits:
        assert pit_looks(t, name, g) == 0, name


def _facing(t: Tile, shape: Rect, back: float) -> tuple[tuple[float, float], float]:
    """A body on the shape's long axis, ``back`` m before its centre on the spawn side, facing it."""
    c, s = math.cos(shape.angle), math.sin(shape.angle)
    sgn = 1.0 if (shape.cx - t.spawn_xy[0]) * c + (shape.cy - t.spawn_xy[1]) * s > 0 else -1.0
    return (shape.cx - sgn * back * c, shape.cy - sgn * back * s), math.atan2(sgn * s, sgn * c)


def test_hidden_features_are_seen_up_close():
    """Control: the same checks do see each hidden feature from nearby (so the test above can fail)."""
    t = generate("islands", 0, resolution=0.1)
    plank = t.feature_shapes("spawn_crossings")[0]
    yaw = math.atan2(plank.cy - t.spawn_xy[1], plank.cx - t.spawn_xy[0])
    assert deck_hits(t, "spawn_crossings", gaze(t, yaw=yaw, tilt=-math.radians(30))) > 0

    t = generate("crests", 0, resolution=0.1)
    bridge = t.feature_shapes("bridges")[0]
    body, yaw = _facing(t, bridge, 0.5 * bridge.length + 0.8)
    assert deck_hits(t, "bridges", gaze(t, body_xy=body, yaw=yaw)) > 0  # even with a level gaze

    for family, name in (("bridges", "decoy_pit"), ("decoys", "decoy_pits")):
        t = generate(family, 0, resolution=0.1)
        p = t.feature_shapes(name)[0]
        body, yaw = _facing(t, p, 0.5 * p.length + 0.25)
        assert pit_looks(t, name, gaze(t, body_xy=body, yaw=yaw, tilt=-math.radians(60))) > 0, family


# -- family-specific structure --------------------------------------------------------------------
def _axis_feasible(t: Tile, feasible: np.ndarray, shape: Rect) -> bool:
    """Whether every cell on the long axis of ``shape`` is feasible."""
    c, s = math.cos(shape.angle), math.sin(shape.angle)
    h = 0.5 * shape.length
    return bool(
        feasible[
            line_cells(t, (shape.cx - h * c, shape.cy - h * s), (shape.cx + h * c, shape.cy + h * s))[::-1]
        ].all()
    )


@pytest.mark.parametrize("seed", [0, 1, HELDOUT[0]])
def test_decoys_exactly_one_clear_bridge_per_side(seed):
    """decoys: of the three bridges on each side, exactly one is traversable end to end."""
    t = generate("decoys", seed, resolution=0.1)
    feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
    bridges = t.feature_shapes("bridges")
    assert len(bridges) == 6
    for side in (lambda b: b.cx < t.spawn_xy[0], lambda b: b.cx > t.spawn_xy[0]):
        clear = [_axis_feasible(t, feasible, b) for b in bridges if side(b)]
        assert len(clear) == 3 and sum(clear) == 1


@pytest.mark.parametrize("seed", [0, 1, HELDOUT[0]])
def test_bridges_one_clear_one_decoy(seed):
    """bridges: the clear bridge is traversable end to end, the decoy is cut by its pit."""
    t = generate("bridges", seed, resolution=0.1)
    feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
    assert _axis_feasible(t, feasible, t.feature_shapes("clear_bridge")[0])
    assert not _axis_feasible(t, feasible, t.feature_shapes("decoy_bridge")[0])


@pytest.mark.parametrize("seed", [0, 1, HELDOUT[0]])
def test_islands_moats_are_fatal_and_crossings_narrow(seed):
    """islands: moats are deeper than Δh_max and crossings feasible, 0.6–0.7 m wide, below the ground."""
    t = generate("islands", seed)
    feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
    ground = float(t.height_at(t.spawn_xy))
    for name in ("spawn_moat", "goal_moat"):
        moat = t.feature_mask(name) & ~t.feature_mask("spawn_crossings") & ~t.feature_mask("goal_crossings")
        assert t.heights[moat].max() < ground - 1.0
    for plank in t.feature_shapes("spawn_crossings") + t.feature_shapes("goal_crossings"):
        assert 0.6 <= plank.width <= 0.7
        assert _axis_feasible(t, feasible, plank)
        deck = float(t.height_at((plank.cx, plank.cy)))
        assert ground - 0.35 < deck < ground - 0.2


@pytest.mark.parametrize("seed", [0, HELDOUT[0]])
def test_pillars_are_tall_and_the_field_has_dead_ends(seed):
    """pillars: the field rises above the camera (> 0.4 m) and the maze has dead-end alleys."""
    t = generate("pillars", seed, resolution=0.1)
    field = t.feature_mask("field")
    assert np.percentile(t.heights[field], 90) > 0.6
    assert t.features["notes"]["dead_ends"] >= 1 and len(t.feature_shapes("dead_ends")) >= 1


@pytest.mark.heavy
@pytest.mark.parametrize("family", FAMILIES)
def test_all_training_and_heldout_seeds(family):
    """Heavy: for 100 training and 100 held-out seeds: connected at 0.025 m, line blocked, features hidden."""
    from scipy import ndimage

    spec = FAMILY_SPECS[family]
    for seed in [*C.TRAIN_SEEDS, *(C.HELDOUT_SEED_OFFSET + k for k in range(100))]:
        t = generate(family, seed)
        feasible = cost.feasible_mask(t.heights, resolution=t.resolution)
        labels, _ = ndimage.label(feasible, structure=np.ones((3, 3), bool))
        (sx, gx), (sy, gy) = t.cell_of([t.spawn_xy, t.goal_xy])
        assert labels[sy, sx] and labels[sy, sx] == labels[gy, gx], seed
        if spec.line_blocked:
            ix, iy = line_cells(t, t.spawn_xy, t.goal_xy)
            assert not feasible[iy, ix].all(), seed
        if spec.hidden:
            coarse = generate(family, seed, resolution=0.1)
            g = gaze(coarse)
            assert all(deck_hits(coarse, n, g) == 0 for n in spec.hidden_decks), seed
            assert all(pit_looks(coarse, n, g) == 0 for n in spec.hidden_pits), seed
