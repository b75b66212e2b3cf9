"""Micro-benchmarks of the per-tile CPU stages of a tile solve (backend-independent NumPy code)."""

from __future__ import annotations

import pytest

from leap.terrain import chain as chain_mod
from leap.terrain import cost as cost_mod
from leap.terrain.families import generate
from leap.terrain.solve import solve_tiles


@pytest.fixture(scope="module")
def solved():
    """One ``islands`` tile (seed 3) at 0.1 m, solved with the NumPy reference."""
    return solve_tiles([generate("islands", 3, resolution=0.1)], backend="numpy")[0]


def test_trace_chain(benchmark, solved):
    """The waypoint chain's descent on φ from x0* to the goal (§5)."""
    t = solved.tile
    benchmark(
        chain_mod.trace_chain,
        solved.phi,
        solved.cost,
        solved.slope,
        resolution=t.resolution,
        start_xy=t.spawn_xy,
    )


def test_cost_fields(benchmark, solved):
    """Feasibility (§3) and the cost fields a(x), s(x) (§4) of one tile."""
    t = solved.tile

    def fields():
        f = cost_mod.feasible_mask(t.heights, resolution=t.resolution)
        return cost_mod.cost_fields(t.heights, f, resolution=t.resolution)

    benchmark(fields)
