"""The mujoco_warp baseline casts against the heightfield surface of docs/go2.md.

Hand-made map (r = 0.5 m, vertices at cell centres x ∈ {0.25, 0.75, 1.25, 1.75}, y ∈ {0.25, 0.75,
1.25}); MuJoCo splits cell (r, c) along (r, c)–(r+1, c+1). In a quad with corner heights z00, z01
(next column), z10 (next row), z11 and local coordinates (u, v) ∈ [0, 1]²: u ≥ v →
z = z00 + u (z01 − z00) + v (z11 − z01); u < v → z = z00 + u (z11 − z10) + v (z10 − z00).
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from leap.bench import mjwarp

H = np.array(
    [
        [0.0, 0.0, 0.2, 0.2],
        [0.0, 0.1, 0.3, 0.2],
        [0.0, 0.0, 0.1, 0.5],
    ],
    dtype=np.float32,
)
R = 0.5

# (origin, unit direction, range by hand) on tile 0; the map's quads are indexed (row, col).
GOLDEN = [
    # vertex (iy=1, ix=2), h = 0.3, from z = 2 straight down
    ((1.25, 0.75, 2.0), (0.0, 0.0, -1.0), 1.7),
    # planar quad (0, 1): z00=0, z01=0.2, z10=0.1, z11=0.3; u=0.6, v=0.2 → 0.12 + 0.02 = 0.14
    ((1.05, 0.35, 2.0), (0.0, 0.0, -1.0), 1.86),
    # non-planar quad (1, 2): z00=0.3, z01=0.2, z10=0.1, z11=0.5; u=0.2, v=0.7 (u < v)
    # → 0.3 + 0.2·0.4 − 0.7·0.2 = 0.24 (the other diagonal would give 0.14)
    ((1.35, 1.10, 2.0), (0.0, 0.0, -1.0), 1.76),
    # same quad, u=0.7, v=0.2 (u ≥ v) → 0.3 − 0.7·0.1 + 0.2·0.3 = 0.29
    ((1.60, 0.85, 2.0), (0.0, 0.0, -1.0), 1.71),
    # slanted (0.6, 0, −0.8) onto (1.35, 1.10, 0.24): the ray's z 0.3733 − 0.6667 u meets the
    # triangle's 0.16 + 0.4 u at u = 0.2, i.e. after exactly 1 m (above the surface before)
    ((0.75, 1.10, 1.04), (0.6, 0.0, -0.8), 1.0),
]
# rays that must miss (+inf): up, past the tile (no side walls on the BVH path), beyond the clip
MISSES = [
    ((1.0, 0.75, 2.0), (0.0, 0.0, 1.0)),
    ((5.0, 5.0, 2.0), (0.0, 0.0, -1.0)),
    ((1.0, 0.75, 20.0), (0.0, 0.0, -1.0)),  # hits at 19.8 m > max_range = 10 m
]
MAX_RANGE = 10.0

needs_mjwarp = pytest.mark.skipif(not mjwarp.available(), reason="mujoco_warp is not installed")


def _frame_with_x(d: np.ndarray) -> np.ndarray:
    """A rotation whose first column (the camera's forward axis) is the unit vector ``d``."""
    d = d / np.linalg.norm(d)
    helper = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, d)
    y /= np.linalg.norm(y)
    return np.stack([d, y, np.cross(d, y)], axis=1)


def _single_rays(cases, tile):
    """N envs with one forward ray each: (tile, origins, rotations, directions (1, 3))."""
    origins = np.array([c[0] for c in cases], np.float32)
    rot = np.stack([_frame_with_x(np.asarray(c[1], np.float64)) for c in cases]).astype(np.float32)
    return np.full(len(cases), tile, np.int32), origins, rot, np.array([[1.0, 0.0, 0.0]], np.float32)


def _mj_ray(mjm, pnt, vec) -> float:
    """MuJoCo's CPU ``mj_ray`` distance (−1 = miss)."""
    import mujoco

    d = mujoco.MjData(mjm)
    mujoco.mj_forward(mjm, d)
    gid = np.zeros(1, np.int32)
    return mujoco.mj_ray(mjm, d, np.asarray(pnt, np.float64), np.asarray(vec, np.float64), None, 1, -1, gid)


def test_hfield_model_follows_the_cell_centre_convention():
    """MuJoCo's own mj_ray on the built model returns the hand-computed ranges (both tiles)."""
    pytest.importorskip("mujoco")
    mjm, offsets = mjwarp.hfield_model(np.stack([H, H + 0.5]), R, gap=3.0)
    np.testing.assert_allclose(offsets, [[0, 0, 0], [4 * R + 3.0, 0, 0]])
    assert mjm.ngeom == 2 and mjm.nhfield == 2
    for o, d, want in GOLDEN:
        assert _mj_ray(mjm, o, d) == pytest.approx(want, abs=1e-5)
        # tile 1 is tile 0 raised by 0.5 m: the same ray 0.5 m higher has the same range
        shifted = (o[0] + offsets[1, 0], o[1], o[2] + 0.5)
        assert _mj_ray(mjm, shifted, d) == pytest.approx(want, abs=1e-5)


def test_hfield_model_rejects_bad_input():
    """Wrong shapes, non-finite heights and bad sizes name the argument."""
    pytest.importorskip("mujoco")
    with pytest.raises(ValueError, match="heights"):
        mjwarp.hfield_model(H, R)
    with pytest.raises(ValueError, match="heights"):
        mjwarp.hfield_model(np.full((1, 3, 1), 0.0), R)
    with pytest.raises(ValueError, match="heights"):
        mjwarp.hfield_model(np.where(H > 0.25, np.nan, H)[None], R)
    with pytest.raises(ValueError, match="resolution"):
        mjwarp.hfield_model(H[None], 0.0)
    with pytest.raises(ValueError, match="base"):
        mjwarp.hfield_model(H[None], R, base=0.0)


def test_cli_says_clearly_when_mujoco_warp_is_missing(monkeypatch):
    """Asking for --baselines mjwarp without mujoco_warp exits with a message naming the package."""
    from leap.bench.cli import main

    monkeypatch.setitem(sys.modules, "mujoco_warp", None)  # import now raises ImportError
    assert not mjwarp.available()
    with pytest.raises(SystemExit, match="mujoco_warp"):
        main(["raycast", "--device", "cpu", "--envs", "1", "--baselines", "column", "mjwarp"])


@pytest.mark.heavy
@needs_mjwarp
def test_mjwarp_ranges_equal_hand_goldens_and_misses_are_inf():
    """Hand-computed ranges on both tiles (NumPy and torch inputs); misses and hits past the clip are +inf.

    Tile 1 is tile 0 raised by 0.5 m; its cameras are raised by 0.5 m too, so the ranges are the same.
    """
    torch = pytest.importorskip("torch")
    heights = np.stack([H, H + 0.5])
    cases = [(o, d) for o, d, _ in GOLDEN] + MISSES
    want = np.array([g for *_, g in GOLDEN] + [np.inf] * len(MISSES), np.float32)
    scene = mjwarp.build_mjwarp_scene(heights, R, num_envs=len(cases), num_rays=1, gap=3.0)
    for tile, lift in ((0, 0.0), (1, 0.5)):
        t, o, rot, d = _single_rays(cases, tile)
        o[:, 2] += lift
        got = mjwarp.mjwarp_raycast(scene, t, o, rot, d, max_range=MAX_RANGE)[:, 0]
        assert got.dtype == np.float32 and got.shape == (len(cases),)
        np.testing.assert_allclose(got, want, atol=1e-5)
        got_t = mjwarp.mjwarp_raycast(scene, *map(torch.from_numpy, (t, o, rot, d)), max_range=MAX_RANGE)
        np.testing.assert_array_equal(got_t.numpy()[:, 0], got)
    with pytest.raises(ValueError, match="origins"):
        mjwarp.mjwarp_raycast(scene, t, o[:2], rot, d, max_range=MAX_RANGE)
    with pytest.raises(ValueError, match="tile"):
        mjwarp.mjwarp_raycast(scene, t + 5, o, rot, d, max_range=MAX_RANGE)
    with pytest.raises(ValueError, match="max_range"):
        mjwarp.mjwarp_raycast(scene, t, o, rot, d, max_range=0.0)
    with pytest.raises(ValueError, match="out"):
        mjwarp.mjwarp_raycast(scene, t, o, rot, d, max_range=MAX_RANGE, out=np.empty((len(cases), 1)))


@pytest.mark.heavy
@needs_mjwarp
def test_mjwarp_matches_mj_ray_and_the_heightfield_mesh(rng):
    """Random downward rays from cameras over a random map: mujoco_warp = mj_ray = BVH heightfield mesh."""
    pytest.importorskip("warp")
    from leap.bench.baseline import build_mesh_scene, bvh_raycast

    heights = (rng.integers(0, 5, (1, 9, 12)) * 0.15).astype(np.float32)
    n, p = 6, 5
    # cameras 2 m up over the interior; rays inside a 30° cone around −z stay over the map
    origins = np.stack([rng.uniform(2.0, 4.0, n), rng.uniform(1.75, 2.75, n), np.full(n, 2.5)], -1)
    rot = np.tile(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), (n, 1, 1))  # x → −z
    tilt = rng.uniform(0, np.radians(30), p)
    az = rng.uniform(-np.pi, np.pi, p)
    dirs = np.stack([np.cos(tilt), np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az)], -1)
    o32, r32, d32 = (x.astype(np.float32) for x in (origins, rot, dirs))
    tile = np.zeros(n, np.int32)
    scene = mjwarp.build_mjwarp_scene(heights, 0.5, num_envs=n, num_rays=p)
    got = mjwarp.mjwarp_raycast(scene, tile, o32, r32, d32, max_range=MAX_RANGE)
    mesh = bvh_raycast(
        build_mesh_scene(heights, 0.5, kind="heightfield"), tile, o32, r32, d32, max_range=MAX_RANGE
    )
    oracle = np.array(
        [[_mj_ray(scene.mjm, origins[i], rot[i] @ dirs[j]) for j in range(p)] for i in range(n)]
    )
    assert np.isfinite(got).all() and (oracle > 0).all()
    np.testing.assert_allclose(got, oracle, atol=1e-4)
    np.testing.assert_allclose(got, mesh, atol=1e-4)


@pytest.mark.heavy
@needs_mjwarp
def test_cli_raycast_with_the_mjwarp_baseline(tmp_path, capsys):
    """`--baselines column heightfield mjwarp` runs on CPU at a tiny size and agrees with the heightfield BVH."""
    from leap.bench.cli import main

    out = tmp_path / "r.json"
    args = ["raycast", "--device", "cpu", "--repeats", "1", "--warmup", "0", "--backends", "numpy"]
    args += ["--envs", "3", "--width", "10", "--height", "6", "--families", "islands"]
    args += ["--tiles-per-family", "2", "--resolution", "0.1", "--json", str(out)]
    main([*args, "--baselines", "column", "heightfield", "mjwarp"])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["bvh_mjwarp_ms"] > 0 and row["mjwarp_rays_only_ms"] > 0
    assert row["bvh_mjwarp_triangles"] > 0
    assert row["mjwarp_heightfield_agreement"] >= 0.99 and row["column_agreement"] >= 0.99
    assert "speedup_numpy_vs_mjwarp" in row
    table = capsys.readouterr().out
    assert "BVH mjwarp [ms]" in table and "mjwarp agreement with heightfield BVH" in table
