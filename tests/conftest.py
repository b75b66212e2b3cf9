"""Shared fixtures for the unit tests."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def single_thread():
    """Run torch single-threaded (tiny tensors on a shared 2-core box: threading only adds contention)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so a failing test fails the same way every run."""
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _serial_tile_solves(monkeypatch):
    """Tests that call a command's ``main`` in-process set ``$LEAP_SOLVE_WORKERS=auto``
    (:func:`leap.terrain.solve.enable_solve_workers`); undo it after each test, so every test starts
    with the library's serial default."""
    monkeypatch.delenv("LEAP_SOLVE_WORKERS", raising=False)
