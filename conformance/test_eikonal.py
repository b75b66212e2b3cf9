"""Eikonal conformance (§4): φ of every backend against the NumPy reference at float32 rounding.

Cross-backend tiles are 160 × 100 cells at 0.1 m (§4), cost fields from random blocky heightmaps;
reachability (finite φ) must agree on every cell, values per the ('eikonal', 'phi') entry.
"""

from __future__ import annotations

import numpy as np
import pytest

from conformance import harness, inputs
from conformance.harness import assert_matches, check_kind, to_device, to_numpy
from leap import constants as C

RES = 0.1
"""Cell size of the cross-backend tiles [m] (§4: 160 × 100 cells)."""


def solve(backend, device, cost, slope, goal, *, resolution=RES, samples=C.EIKONAL_SAMPLES, **kw):
    """eikonal_solve on ``device`` inputs; checks the output kinds; returns (phi, sweeps, residual) in NumPy."""
    res = backend.eikonal_solve(
        to_device(cost, device),
        to_device(slope, device),
        to_device(goal, device),
        resolution=resolution,
        samples=samples,
        **kw,
    )
    check_kind("phi", res.phi, device, dtype="float32", shape=cost.shape)
    t = cost.shape[0]
    assert isinstance(res.sweeps, np.ndarray) and res.sweeps.dtype == np.int64 and res.sweeps.shape == (t,), (
        f"sweeps must be a host int64 array of shape ({t},), got {type(res.sweeps).__name__} {getattr(res.sweeps, 'dtype', '')}"
    )
    assert (
        isinstance(res.residual, np.ndarray)
        and res.residual.dtype == np.float64
        and res.residual.shape == (t,)
    ), f"residual must be a host float64 array of shape ({t},)"
    return to_numpy(res.phi), res.sweeps, res.residual


def compare(phi_c, phi_r, *, context=""):
    assert_matches("eikonal", "reachable", np.isfinite(phi_c), np.isfinite(phi_r), context=context)
    assert_matches("eikonal", "phi", phi_c, phi_r, context=context)


def _random_case(key: str):
    rng = harness.rng_for("eikonal", key)
    heights = inputs.blocky_heights(rng, 2, 100, 160)
    cost, slope = inputs.cost_fields(heights, RES)
    return cost, slope, inputs.goal_discs(rng, cost, RES)


def test_random_tiles(backend, device, reference):
    """Two random 160 × 100 tiles at 0.1 m (walls, slopes, pits): same reachability, φ within float32 rounding."""
    cost, slope, goal = harness.cached(("eikonal-inputs",), lambda: _random_case("tiles"))
    ref = harness.cached(("eikonal-ref",), lambda: reference.eikonal_solve(cost, slope, goal, resolution=RES))
    phi, sweeps, residual = solve(backend, device, cost, slope, goal)
    assert np.isfinite(ref.phi).mean() > 0.3, "the random tiles should be mostly reachable"
    compare(phi, ref.phi, context="random tiles")
    converged = ref.residual < C.EIKONAL_TOL
    assert (residual[converged] < C.EIKONAL_TOL).all(), (
        f"the candidate did not converge where the reference did: {residual}"
    )
    assert (sweeps >= 1).all()


def _small_tiles() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four 16 × 24 tiles: all infeasible but the goal; no goal; goals on the border; a walled pocket."""
    t, h, w = 4, 16, 24
    rng = harness.rng_for("eikonal", "small")
    cost = rng.uniform(1.0, 3.0, size=(t, h, w)).astype(np.float32)
    slope = rng.normal(0.0, 0.5, size=(t, h, w, 2)).astype(np.float32)
    goal = np.zeros((t, h, w), bool)
    cost[0] = np.inf  # 0: every cell infeasible; a goal cell stays 0
    goal[0, 5, 7] = True
    # 1: no goal at all → φ = +inf everywhere
    goal[2, 0, :] = True  # 2: the whole bottom border row and one corner
    goal[2, h - 1, w - 1] = True
    cost[3, :, 10] = np.inf  # 3: a wall splits the tile; the goal on one side
    goal[3, 8, 3] = True
    cost[3, 4:7, 15:18] = np.inf  # and a ring-shaped obstacle with an enclosed cell
    cost[3, 5, 16] = 1.0
    return cost, slope, goal


@pytest.mark.parametrize("samples", [2, C.EIKONAL_SAMPLES])
def test_edge_tiles(backend, device, reference, samples):
    """All-infeasible, goal-less, border-goal and walled tiles (K = 2 and K = 9): same φ, +inf where unreachable."""
    cost, slope, goal = _small_tiles()
    ref = reference.eikonal_solve(cost, slope, goal, resolution=RES, samples=samples)
    assert ref.phi[0, 5, 7] == 0 and np.isinf(np.delete(ref.phi[0].ravel(), 5 * 24 + 7)).all()
    assert np.isinf(ref.phi[1]).all() and np.isinf(ref.phi[3, :, 10:]).all() and np.isinf(ref.phi[3, 5, 16])
    phi, _, _ = solve(backend, device, cost, slope, goal, samples=samples)
    compare(phi, ref.phi, context=f"edge tiles, K = {samples}")


def test_tiny_shapes(backend, device, reference):
    """A 1 × 1 goal tile and a 1 × 7 corridor at 0.5 m (isotropic): φ = 0 and the corridor distances."""
    one = solve(
        backend,
        device,
        np.ones((1, 1, 1), np.float32),
        np.zeros((1, 1, 1, 2), np.float32),
        np.ones((1, 1, 1), bool),
        resolution=0.5,
    )[0]
    np.testing.assert_array_equal(one, np.zeros((1, 1, 1), np.float32))
    cost = np.ones((1, 1, 7), np.float32)
    goal = np.zeros((1, 1, 7), bool)
    goal[0, 0, 2] = True
    ref = reference.eikonal_solve(cost, np.zeros((1, 1, 7, 2), np.float32), goal, resolution=0.5)
    np.testing.assert_allclose(ref.phi[0, 0], [1.0, 0.5, 0.0, 0.5, 1.0, 1.5, 2.0], rtol=1e-6)
    phi = solve(backend, device, cost, np.zeros((1, 1, 7, 2), np.float32), goal, resolution=0.5)[0]
    compare(phi, ref.phi, context="1 × 7 corridor")
