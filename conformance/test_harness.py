"""The harness itself: it must fail on real differences and excuse only proven-ambiguous ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

import leap
from conformance import harness
from conformance.harness import assert_matches, mismatches
from conformance.test_raycast import R_EDGE, _edge_tile, _frame, ambiguous_rays


def test_mismatch_rule():
    """|c − r| ≤ atol + rtol·|r| passes; beyond it, finite vs inf, or NaN fails."""
    ref = np.array([0.0, 5.0, np.inf, 1.0, 2.0], np.float32)
    ok = np.array([9e-5, 5.0 + 5e-4, np.inf, 1.0, 2.0], np.float32)
    assert not mismatches("raycast", "ranges", ok, ref).any()
    bad = np.array([2e-4, 5.0 + 7e-4, 9.0, np.nan, -np.inf], np.float32)
    np.testing.assert_array_equal(mismatches("raycast", "ranges", bad, ref), [True] * 5)


def test_failure_names_the_seed_and_ambiguous_cap():
    """A failure message carries the replay seed; ambiguous differences are capped by max_fraction."""
    ref = np.zeros(1000, np.float32)
    cand = ref.copy()
    cand[0] = 1.0
    with pytest.raises(AssertionError, match=f"LEAP_CONFORMANCE_SEED={harness.SEED}"):
        assert_matches("raycast", "ranges", cand, ref)
    amb = np.zeros(1000, bool)
    amb[:2] = True
    assert_matches("raycast", "ranges", cand, ref, ambiguous=amb)  # 1 ≤ floor(1e-3 · 1000)
    cand[1] = 1.0
    with pytest.raises(AssertionError, match="2 ambiguous"):
        assert_matches("raycast", "ranges", cand, ref, ambiguous=amb)


def test_only_grazing_rays_are_excused():
    """A flipped result on a ray skimming a column top is explained by the perturbed reference; on a plain ray it is not."""
    ref_backend = leap.get_backend("numpy")
    heights = _edge_tile()
    origins = np.array(
        [[0.25, 0.625, 1.0], [0.25, 0.625, 0.5]], np.float32
    )  # level with the 1 m top; well below it
    cam = {
        "tile": np.zeros(2, np.int32),
        "origins": origins,
        "rotations": np.array([_frame(np.array([1.0, 0.0, 0.0]))] * 2, np.float32),
        "goals": np.zeros((2, 4), np.float32),
    }
    dirs = np.array([[1.0, 0.0, 0.0]], np.float32)
    ref = ref_backend.raycast(
        ref_backend.scene(heights, resolution=R_EDGE),
        cam["tile"],
        cam["origins"],
        cam["rotations"],
        dirs,
        cam["goals"],
        max_range=10.0,
    )
    np.testing.assert_allclose(ref[0][:, 0], [0.75, 0.75])
    flipped = (np.full((2, 1), math.inf, np.float32), ref[1])  # both "miss" the block
    amb = ambiguous_rays(ref_backend, heights, R_EDGE, cam, dirs, 10.0, flipped, ref)
    np.testing.assert_array_equal(amb[:, 0], [True, False])
