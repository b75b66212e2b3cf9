"""The solved-tile cache: round trip, keying, atomic writes, corrupt and stale entries (φ solved once)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from terrain_helpers import CountingBackend

from leap.terrain import cache
from leap.terrain.families import GENERATOR_VERSION

R = 0.1
FAMILY, SEED = "bridges", 2


def _same(a, b) -> None:
    for k in ("feasible", "cost", "slope", "phi"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.chain.points, b.chain.points)
    np.testing.assert_array_equal(a.chain.arclength, b.chain.arclength)
    assert (a.phi_spawn, a.sweeps, a.residual) == (b.phi_spawn, b.sweeps, b.residual)
    np.testing.assert_array_equal(a.tile.heights, b.tile.heights)


def test_round_trip_solves_phi_once(tmp_path):
    """A second load_or_solve reads the entry: no eikonal call, identical arrays and chain."""
    be = CountingBackend()
    first = cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    second = cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    assert be.batches == [1]
    _same(first, second)
    files = sorted(p.name for p in (tmp_path / FAMILY).iterdir())
    assert files == [f"{FAMILY}-s{SEED}-r0.1-g{GENERATOR_VERSION}-f{cache.FORMAT_VERSION}.npz"]


def test_many_batches_the_misses_only(tmp_path):
    """load_or_solve_many solves only the missing entries, in one batch."""
    be = CountingBackend()
    cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    out = cache.load_or_solve_many(
        [(FAMILY, SEED), ("decoys", 1), ("decoys", 2)], resolution=R, backend=be, cache_dir=tmp_path
    )
    assert be.batches == [1, 2]
    assert [(s.tile.family, s.tile.seed) for s in out] == [(FAMILY, SEED), ("decoys", 1), ("decoys", 2)]


def test_keys_separate_family_seed_resolution_and_version(tmp_path, monkeypatch):
    """Entries are keyed by family, seed, resolution and generator version; a version bump misses."""
    paths = {
        cache.cache_path(f, s, resolution=r, cache_dir=tmp_path)
        for f, s, r in [("bridges", 1, 0.1), ("bridges", 2, 0.1), ("decoys", 1, 0.1), ("bridges", 1, 0.025)]
    }
    assert len(paths) == 4
    be = CountingBackend()
    cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    monkeypatch.setattr(cache, "GENERATOR_VERSION", GENERATOR_VERSION + 1)
    cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    assert be.batches == [1, 1]
    assert len(list((tmp_path / FAMILY).glob("*.npz"))) == 2


def test_default_dir_follows_env(tmp_path, monkeypatch):
    """The default cache root is $LEAP_CACHE_DIR, else ~/.cache/leap/tiles."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "c"))
    assert cache.default_cache_dir() == tmp_path / "c"
    assert cache.cache_path("crests", 4, resolution=0.1).parent == tmp_path / "c" / "crests"
    monkeypatch.delenv("LEAP_CACHE_DIR")
    assert cache.default_cache_dir() == Path.home() / ".cache" / "leap" / "tiles"


def test_crash_mid_write_leaves_no_entry(tmp_path, monkeypatch):
    """A crash while writing leaves neither an entry nor a temporary file; the next call solves again."""
    real = np.savez_compressed

    def crash(f, **arrays):
        f.write(b"PK\x03\x04 half an archive")
        raise KeyboardInterrupt("simulated crash mid-write")

    monkeypatch.setattr(cache.np, "savez_compressed", crash)
    be = CountingBackend()
    with pytest.raises(KeyboardInterrupt):
        cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    assert list((tmp_path / FAMILY).iterdir()) == []
    monkeypatch.setattr(cache.np, "savez_compressed", real)
    cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    assert be.batches == [1, 1]


@pytest.mark.parametrize("damage", ["garbage", "truncated", "flipped", "stale", "empty"])
def test_corrupt_or_stale_entry_is_resolved(tmp_path, damage):
    """A garbage, truncated, bit-flipped, empty or other tile's entry is detected and re-solved, not a crash."""
    be = CountingBackend()
    good = cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    path = cache.cache_path(FAMILY, SEED, resolution=R, cache_dir=tmp_path)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not an npz file at all")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":
        mid = len(data) // 2
        path.write_bytes(data[:mid] + bytes([data[mid] ^ 0xFF]) + data[mid + 1 :])
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # another tile's entry under this name
        other = cache.load_or_solve(FAMILY, SEED + 1, resolution=R, backend=be, cache_dir=tmp_path)
        cache.save(other, path)
    n = len(be.batches)
    again = cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)
    assert len(be.batches) == n + 1
    _same(good, again)
    third = cache.load_or_solve(FAMILY, SEED, resolution=R, backend=be, cache_dir=tmp_path)  # repaired
    assert len(be.batches) == n + 1
    _same(good, third)


def test_bad_request_is_refused_before_solving(tmp_path):
    """Unknown families and bad resolutions raise before anything is solved or written."""
    with pytest.raises(ValueError, match="family"):
        cache.load_or_solve("mesa", 0, resolution=R, cache_dir=tmp_path)
    with pytest.raises(ValueError, match="resolution"):
        cache.load_or_solve(FAMILY, 0, resolution=0.03, cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())
