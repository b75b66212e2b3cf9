"""Solving tiles (§3–§5): batching, agreement with a one-tile solve, and clear failures."""

from __future__ import annotations

import numpy as np
import pytest
from terrain_helpers import CountingBackend

from leap.terrain.families import generate
from leap.terrain.solve import solve_tile, solve_tiles
from leap.terrain.tile import Tile


def _corridor(wall: bool) -> Tile:
    """A flat 2 × 1 m tile at r = 0.1 m, optionally cut in two by a 1 m high wall at x ≈ 1 m."""
    h = np.zeros((10, 20), np.float32)
    if wall:
        h[:, 9:11] = 1.0
    return Tile(
        family="islands",
        seed=0,
        resolution=0.1,
        heights=h,
        spawn_xy=(0.45, 0.55),
        spawn_yaw=0.0,
        goal_xy=(1.55, 0.55),
        goal_z=1.0,
        features={},
    )


def test_flat_corridor_golden():
    """On flat ground far from walls φ(x0*) is the straight distance plus the clearance penalty: finite,
    and the chain is a straight line from x0* into the goal cell."""
    s = solve_tile(_corridor(wall=False), backend=CountingBackend())
    assert s.feasible.shape == (10, 20) and s.cost.shape == (10, 20) and s.slope.shape == (10, 20, 2)
    # 1.1 m apart; every cell of a 1 m wide tile is within δ = 0.575 m of the border band, so
    # a(x) > 1 and φ(x0*) > 1.1 m, but it stays below the worst case a ≤ 1 + 10·0.575² ≈ 4.3.
    assert 1.1 < s.phi_spawn < 1.1 * 4.31
    np.testing.assert_allclose(s.chain.points[0], (0.45, 0.55), atol=1e-6)
    np.testing.assert_allclose(s.chain.points[:, 1], 0.55, atol=0.06)
    assert s.sweeps >= 1 and s.residual < 1e-5


def test_unreachable_goal_is_a_clear_error():
    """A wall between spawn and goal makes φ(x0*) infinite: solve_tile raises naming the tile."""
    with pytest.raises(ValueError, match=r"φ\(x0\*\) is not finite"):
        solve_tile(_corridor(wall=True), backend="numpy")


def test_batch_solves_each_group_once_and_matches_single_solves():
    """solve_tiles solves same-shape tiles in one batched eikonal call; the result equals solve_tile's."""
    tiles = [generate("bridges", 0, resolution=0.1), generate("decoys", 0, resolution=0.1), _corridor(False)]
    be = CountingBackend()
    batch = solve_tiles(tiles, backend=be)
    assert sorted(be.batches) == [1, 2]  # (100, 160) tiles together, the (10, 20) tile alone
    single = solve_tile(tiles[1], backend=be)
    np.testing.assert_array_equal(batch[1].phi, single.phi)
    np.testing.assert_array_equal(batch[1].chain.points, single.chain.points)
    assert [s.tile for s in batch] == tiles


def test_device_puts_the_solve_inputs_on_it_for_torch_backends():
    """With device='cpu' a torch-taking backend receives torch tensors (NumPy otherwise) and the
    solved tile is the same as with NumPy inputs."""
    import torch

    seen = []

    class TorchCounting(CountingBackend):
        accepts_torch = True

        def _eikonal(self, cost, slope, goal_mask, resolution, samples, tol, max_sweeps):
            seen.append(type(cost))
            as_np = [x.numpy() if isinstance(x, torch.Tensor) else x for x in (cost, slope, goal_mask)]
            return super()._eikonal(*as_np, resolution, samples, tol, max_sweeps)

    tile = _corridor(False)
    on_device = solve_tiles([tile], backend=TorchCounting(), device="cpu")[0]
    plain = solve_tiles([tile], backend=TorchCounting())[0]
    assert seen == [torch.Tensor, np.ndarray]
    np.testing.assert_array_equal(on_device.phi, plain.phi)
    assert solve_tiles([tile], backend=CountingBackend(), device="cpu")[0].phi.dtype == np.float32


def test_bad_arguments():
    """Non-tiles and unknown backends are refused with a message naming them."""
    with pytest.raises(TypeError, match=r"tiles\[0\]"):
        solve_tiles([np.zeros((4, 4))])  # type: ignore[list-item]
    with pytest.raises(Exception, match="unknown backend 'nope'"):
        solve_tile(_corridor(False), backend="nope")
    with pytest.raises(TypeError, match="backend"):
        solve_tile(_corridor(False), backend=3)  # type: ignore[arg-type]


def test_worker_processes_give_the_same_tiles_and_bad_counts_are_refused(monkeypatch):
    """The per-tile CPU stages in 2 spawned processes give bit-identical tiles to the serial path;
    workers and $LEAP_SOLVE_WORKERS are validated, naming them."""
    tiles = [generate(f, 1, resolution=0.2) for f in ("islands", "pillars", "crests")]
    serial = solve_tiles(tiles, backend="numpy", workers=1)
    pooled = solve_tiles(tiles, backend="numpy", workers=2)
    for a, b in zip(serial, pooled, strict=True):
        for key in ("feasible", "cost", "slope", "phi"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
        np.testing.assert_array_equal(a.chain.points, b.chain.points)
        assert a.phi_spawn == b.phi_spawn and a.tile is tiles[serial.index(a)]
    with pytest.raises(ValueError, match="workers"):
        solve_tiles(tiles, backend="numpy", workers=0)
    monkeypatch.setenv("LEAP_SOLVE_WORKERS", "many")
    with pytest.raises(ValueError, match="LEAP_SOLVE_WORKERS"):
        solve_tiles(tiles, backend="numpy")


def test_default_worker_count_follows_the_environment(monkeypatch):
    """Unset: serial (library callers need no main guard); an integer: capped at the job count; auto:
    serial below 8 tiles, else one per core; the command-line tools opt in with enable_solve_workers."""
    import os

    from leap.terrain import solve as S

    assert "LEAP_SOLVE_WORKERS" not in os.environ and S._default_workers(100) == 1
    monkeypatch.setenv("LEAP_SOLVE_WORKERS", "3")
    assert S._default_workers(100) == 3 and S._default_workers(2) == 2
    monkeypatch.setenv("LEAP_SOLVE_WORKERS", "auto")
    assert S._default_workers(7) == 1 and S._default_workers(100) == min(os.cpu_count() or 1, 32)
    monkeypatch.delenv("LEAP_SOLVE_WORKERS")
    S.enable_solve_workers()
    assert os.environ["LEAP_SOLVE_WORKERS"] == "auto"
    monkeypatch.setenv("LEAP_SOLVE_WORKERS", "2")
    S.enable_solve_workers()  # an explicit setting wins
    assert os.environ["LEAP_SOLVE_WORKERS"] == "2"
