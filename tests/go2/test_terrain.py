"""Locomotion terrains: the MuJoCo height field equals the project heightmap; patch features exist."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from leap.go2.model import HeightField, build_model
from leap.go2.terrain import KINDS, TerrainConfig, make_terrain, patch_ops, single_patch


def _ray_height(m, d, x, y, top=5.0):
    geomid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(m, d, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert geomid[0] == m.geom("terrain").id
    return top - dist


def test_hfield_matches_heightmap_at_cell_centres():
    """mj_ray straight down at cell centres hits h[iy, ix] (a hand-made 4 × 5 map with an offset origin)."""
    h = np.array(
        [
            [0.0, 0.1, 0.2, 0.0, -0.3],
            [0.0, 0.0, 0.5, 0.0, 0.0],
            [0.25, 0.0, 0.0, 0.0, 0.4],
            [0.0, -0.1, 0.0, 0.3, 0.0],
        ],
        np.float32,
    )
    field = HeightField(heights=h, resolution=0.5, origin=(1.0, -2.0))
    m = build_model(field)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for iy, ix in [(0, 0), (0, 4), (1, 2), (2, 0), (2, 4), (3, 3), (3, 1)]:
        x, y = 1.0 + (ix + 0.5) * 0.5, -2.0 + (iy + 0.5) * 0.5
        # float32 storage of the normalised elevation: error ≲ 1e−7 · span.
        assert _ray_height(m, d, x, y) == pytest.approx(float(h[iy, ix]), abs=1e-5), (ix, iy)
    # Between two centres MuJoCo interpolates linearly (documented deviation from the column model).
    x_mid, y = 1.0 + 2.0 * 0.5, -2.0 + 1.5 * 0.5  # halfway between (ix 1, iy 1) = 0 and (ix 2, iy 1) = 0.5
    assert _ray_height(m, d, x_mid, y) == pytest.approx(0.25, abs=1e-5)
    # height_at is the column model: the whole cell has its height.
    assert field.height_at(np.array([1.0 + 2 * 0.5 + 0.01]), np.array([-2.0 + 0.5 + 0.49]))[
        0
    ] == pytest.approx(0.5)


def test_robot_stands_on_training_map_at_heightmap_height():
    """A foot contact on the map lies at the heightmap height (contact z = h at the foot's cell)."""
    t = make_terrain(TerrainConfig(levels=1, patch=4.0, resolution=0.05, jitter=0.0))
    m = build_model(t.field)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[:2] = t.patch_centre(0, KINDS.index("flat"))
    for _ in range(200):
        mujoco.mj_step(m, d)
    terrain = m.geom("terrain").id
    zs = [d.contact[i].pos[2] for i in range(d.ncon) if terrain in (d.contact[i].geom1, d.contact[i].geom2)]
    assert zs and np.allclose(zs, 0.0, atol=2e-3)


def test_training_map_layout_and_features():
    """Map shape = levels·patch × kinds·patch; pits have gaps, planks a deep pit, steps rise with difficulty."""
    cfg = TerrainConfig(levels=3, patch=6.0, resolution=0.1, jitter=0.0)
    t = make_terrain(cfg)
    assert t.field.heights.shape == (180, 240)  # (3·6/0.1, 4·6/0.1)
    h = t.field.heights

    def patch(level, kind):
        k = KINDS.index(kind)
        return h[level * 60 : (level + 1) * 60, k * 60 : (k + 1) * 60]

    assert np.all(patch(0, "flat") == 0.0)
    assert patch(2, "pits").min() == pytest.approx(-0.4)
    assert patch(2, "planks").min() == pytest.approx(-0.4)
    assert np.allclose(t.patch_centre(1, 2), [15.0, 9.0])
    steps_easy = np.ptp(patch(1, "steps"))
    steps_hard = np.ptp(patch(2, "steps"))
    assert steps_hard > steps_easy > 0


def test_patch_ops_validate_and_single_patch_is_centred():
    """Unknown kinds/difficulties are rejected; a single plank patch has its platform at the origin."""
    with pytest.raises(ValueError, match="kind"):
        patch_ops("lava", 0.5, 0, 0, 6.0)
    with pytest.raises(ValueError, match="difficulty"):
        patch_ops("pits", 1.5, 0, 0, 6.0)
    f = single_patch("planks", 1.0, resolution=0.1)
    assert f.origin == (-3.0, -3.0)
    xs = np.array([0.0, 2.0, 0.0, 1.5])
    ys = np.array([0.0, 0.0, 1.2, 1.5])  # centre, on the +x plank, on the +y plank, in the pit
    assert np.allclose(f.height_at(xs, ys), [0.0, 0.0, 0.0, -0.4])


def test_terrain_is_deterministic():
    """Same config ⇒ bit-identical map (jitter seeded)."""
    a = make_terrain(TerrainConfig(levels=1, patch=4.0, resolution=0.1)).field.heights
    b = make_terrain(TerrainConfig(levels=1, patch=4.0, resolution=0.1)).field.heights
    assert np.array_equal(a, b)


def test_clearance_support_bridges_every_training_gap():
    """The foot-clearance ground (support field of CLEARANCE_SUPPORT_RADIUS) spans every pit ring of the
    default map, up to the widest gap, while the deep pit around the planks stays a pit."""
    from leap.go2.model import support_field
    from leap.go2.rewards import CLEARANCE_SUPPORT_RADIUS

    t = make_terrain(TerrainConfig())
    c = t.config
    n = round(c.patch / c.resolution)
    sup = support_field(t.field, CLEARANCE_SUPPORT_RADIUS).heights
    pits, planks = KINDS.index("pits"), KINDS.index("planks")
    for level in range(c.levels):
        rows = slice(level * n, (level + 1) * n)
        assert t.field.heights[rows, pits * n : (pits + 1) * n].min() < -0.35
        assert sup[rows, pits * n : (pits + 1) * n].min() > -0.1
        assert sup[rows, planks * n : (planks + 1) * n].min() < -0.35
