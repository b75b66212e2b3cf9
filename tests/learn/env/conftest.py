"""Fixtures of the environment tests: hand-made solved tiles (built by ``envtools``)."""

from __future__ import annotations

import pytest
from envtools import HandSolved, flat_heights, paint, solved_tile


@pytest.fixture(scope="session")
def flat_tile() -> HandSolved:
    """Flat 4 m × 3 m tile, goal at (3.5, 1.5), chain a straight line from (0.5, 1.5)."""
    return solved_tile(flat_heights(), goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])


@pytest.fixture(scope="session")
def pillar_tile() -> HandSolved:
    """Flat tile with a 1 m high, 0.6 m wide pillar at x ∈ [2.0, 2.6), y ∈ [1.2, 1.8)."""
    h = flat_heights()
    paint(h, 2.0, 2.6, 1.2, 1.8, 1.0)
    return solved_tile(h, goal_xy=(3.5, 2.7), chain=[(0.5, 1.5), (1.5, 2.6), (3.5, 2.7)], seed=3)


@pytest.fixture(scope="session")
def platform_tile() -> HandSolved:
    """A 0.5 m high platform x ∈ [0, 2.5) surrounded by ground at 0 (a drop of 0.5 m > Δh_max)."""
    h = flat_heights()
    paint(h, 0.0, 2.5, 0.0, 3.0, 0.5)
    return solved_tile(h, goal_xy=(1.0, 1.5), chain=[(2.0, 1.5), (1.0, 1.5)], family="islands", seed=7)


@pytest.fixture(autouse=True)
def _one_torch_thread(single_thread):
    """Tiny tensors on a shared 2-core box: intra-op threads only contend (5× slower). Restored after."""
