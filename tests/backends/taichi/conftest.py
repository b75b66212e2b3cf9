"""Fixtures for the Taichi backend tests (tiny sizes; Taichi initialises on CPU on first use)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def tb():
    """The registered Taichi backend (initialises Taichi on the CPU at its first operation)."""
    import leap

    return leap.get_backend("taichi")


@pytest.fixture(scope="session")
def nb():
    """The NumPy reference backend."""
    import leap

    return leap.get_backend("numpy")


@pytest.fixture
def cast(tb):
    """``cast(heights, origin, direction, ...)`` → (range, goal bit) of one ray on the Taichi backend."""
    return lambda *args, **kw: _cast_one(tb, *args, **kw)


def _cast_one(
    backend,
    heights,
    origin,
    direction,
    *,
    resolution=1.0,
    goal=(0.0, 0.0, 0.0, 0.0),
    max_range=10.0,
    accel=None,
):
    """Range and goal bit of one ray (identity camera rotation) on one tile."""
    h = np.asarray(heights, np.float32)[None]
    if accel is not None:
        from leap.backends.taichi import TaichiBackend

        backend = TaichiBackend(accel=accel)
    scene = backend.scene(h, resolution=resolution)
    d = np.asarray(direction, np.float64)
    d = (d / np.linalg.norm(d)).astype(np.float32)[None]
    ranges, hit = backend.raycast(
        scene,
        np.zeros(1, np.int32),
        np.asarray([origin], np.float32),
        np.eye(3, dtype=np.float32)[None],
        d,
        np.asarray([goal], np.float32),
        max_range=max_range,
    )
    return float(ranges[0, 0]), bool(hit[0, 0])
