"""The one tolerance table of the conformance suite: how close a backend must be to the reference.

An entry is looked up by ``(op, output)``. A candidate value c matches the reference value r when

    |c − r| ≤ atol + rtol·|r|        (±inf must match exactly; NaN never matches)

and an output passes when every element matches, except elements the test marks *ambiguous*
(a ray grazing a column edge, a view cell whose centre lies on a cell boundary up to float32
rounding): those may differ, but at most ``floor(max_fraction · size)`` of them. Ambiguity is
always decided from the inputs (or the reference under a perturbation), never from the candidate
alone, so a wrong backend cannot hide behind it.

The kernels of the accelerated backends run in float32; the NumPy reference computes in float64
and rounds once to float32 (§1). The sizes below are float32 rounding of the quantity, with a
margin, as measured against a float32 emulation of each op (numbers in docs/conformance.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leap import constants as C

EPS32 = float(np.finfo(np.float32).eps)
"""float32 machine epsilon, 2⁻²³ ≈ 1.19e-7."""


@dataclass(frozen=True, kw_only=True)
class Tolerance:
    """How close one output of one op must be to the reference."""

    atol: float = 0.0
    """Absolute tolerance (in the output's unit)."""
    rtol: float = 0.0
    """Tolerance relative to |reference|."""
    max_fraction: float = 0.0
    """Fraction of the elements that may differ when marked ambiguous by the test."""
    reason: str
    """Why the entry has this size."""


TOLERANCES: dict[tuple[str, str], Tolerance] = {
    # -- raycast (§7) ---------------------------------------------------------------------------
    ("raycast", "ranges"): Tolerance(
        atol=1e-4,
        rtol=1e-4,
        max_fraction=1e-3,
        reason="§7: exact means within 1e-4 m·(1 + t) of the float64 reference. A float32 kernel "
        "is ~1e-6 m off at t = 10 m, so this leaves a 100× margin. Ambiguous rays (grazing a "
        "column edge or the range clip, see ('raycast', 'grazing')) may differ, hit/miss "
        "included, on at most 0.1 % of the rays of a batch; a ray that differs and is not "
        "ambiguous fails the test whatever the fraction.",
    ),
    ("raycast", "goal_hit"): Tolerance(
        max_fraction=1e-3,
        reason="§7: the goal bit is a boolean, exact, except on ambiguous rays: grazing (as for "
        "the ranges), tangent to the sphere, or meeting sphere and terrain at the same range "
        "(|t_sphere − t_terrain| within the range tolerance); same 0.1 % cap as the ranges.",
    ),
    ("raycast", "ranges_on_edges"): Tolerance(
        atol=1e-4,
        rtol=1e-4,
        max_fraction=1.0,
        reason="Rays built to run exactly along grid lines, through grid corners or level with a "
        "column top are all grazing: any of them may differ, but each difference must still "
        "be explained by a perturbed reference (never a NaN, never an arbitrary value).",
    ),
    ("raycast", "goal_hit_on_edges"): Tolerance(
        max_fraction=1.0, reason="As ('raycast', 'ranges_on_edges'), for the goal bit."
    ),
    ("raycast", "grazing"): Tolerance(
        atol=4 * C.GRAZING_EPS,
        rtol=4 * C.GRAZING_EPS,
        reason="Size δ [m] of the perturbation that defines an ambiguous ray: a ray is ambiguous "
        "when the reference, cast again with its origin moved by ±δ along x, y, z or the ray, "
        "gives the candidate's answer. δ = 4e-6·(1 + |o|∞ + t): the spec's 1e-6 m grazing "
        "distance is below the float32 spacing of world coordinates beyond 8 m (9.5e-7 m), "
        "so it is scaled to ~4 float32 ulps of the hit point's coordinates.",
    ),
    # -- eikonal (§4) ---------------------------------------------------------------------------
    ("eikonal", "reachable"): Tolerance(
        reason="Whether φ is finite is decided by the feasibility graph alone (no rounding): it must "
        "agree on every cell."
    ),
    ("eikonal", "phi"): Tolerance(
        atol=4 * C.EIKONAL_TOL,
        rtol=1e-5,
        reason="§4: 'at float32 rounding relative to φ'. A float32 Jacobi iterate accumulates about "
        "one rounding (6e-8 relative) per cell along a path of ≤ ~300 cells at 0.1 m, so ~1e-5·φ "
        "is a worst case (measured: |Δφ| ≤ 1.7e-5 m at φ ≤ 22 m, i.e. ≤ 1e-6·(1 + φ), Taichi and "
        "Warp CPU on 160 × 100 tiles); atol = 4·tol covers two iterations that stop on either "
        "side of the 1e-5 m threshold. No ambiguous cells: the operator has no floor().",
    ),
    # -- belief statistics (§8), after every update --------------------------------------------
    ("belief", "origin"): Tolerance(
        reason="Grid origin (int32 cells): exact. Inputs keep the agent ≥ 5 % of a cell away from "
        "cell boundaries, so floor(xy / r) is the same in float32 and float64."
    ),
    ("belief", "n"): Tolerance(
        atol=1e-5,
        rtol=1e-5,
        reason="Point weight: float32 decay/diffusion/scatter, summed in any order (atomics). "
        "Relative 1e-5 ≈ 80 float32 roundings of the cell's own value; atol covers cells that "
        "only received diffusion shares (≈ λ·n).",
    ),
    ("belief", "s1"): Tolerance(
        atol=1e-4,
        rtol=1e-5,
        reason="Σz [m]: as n, plus cancellation between positive and negative heights of up to "
        "~3 m: atol 1e-4 m ≈ float32 rounding of a sum of ~100 terms of 3 m.",
    ),
    ("belief", "s2"): Tolerance(
        atol=1e-4,
        rtol=1e-5,
        reason="Σz² [m²]: non-negative terms, so relative rounding dominates; atol as for S1.",
    ),
    ("belief", "goal"): Tolerance(
        atol=1e-6,
        rtol=4e-6,
        reason="Goal hits: decayed counts (α·G + integers) summed by atomics in any order: ~32 "
        "float32 roundings (measured ≤ 1.9e-6 on G ≈ 40, Warp CPU).",
    ),
    ("belief", "visits"): Tolerance(
        atol=1e-6, rtol=4e-6, reason="Visits: decayed counts (α·V + 1): as ('belief', 'goal')."
    ),
    # -- belief view (§8) -----------------------------------------------------------------------
    ("belief_view", "mu"): Tolerance(
        atol=2e-5,
        rtol=1e-5,
        max_fraction=0.01,
        reason="μ̂ = (S1 − n·z_t)/(κ0 + n) [m] in float32 from float32 statistics: the statistics' "
        "own tolerance divided by κ0 + n ≥ 1, plus one rounding of heights of ~3 m. "
        "Ambiguous cells: see ('belief_view', 'floor_band').",
    ),
    ("belief_view", "sigma"): Tolerance(
        atol=4e-3,
        rtol=1e-4,
        max_fraction=0.01,
        reason="σ̂ = sqrt(σ̂²) [m]: σ̂² is a difference of terms ~z² (≤ ~10 m²), so float32 gives "
        "|Δσ̂²| ≲ 1e-5 m², and near σ̂ = 0 the square root amplifies it: |Δσ̂| ≤ sqrt(|Δσ̂²|) "
        "≈ 3.2e-3 m. Where σ̂ is large the rtol term applies.",
    ),
    ("belief_view", "n_hits"): Tolerance(
        atol=1e-5, rtol=1e-5, max_fraction=0.01, reason="The stored n, read as is: same as ('belief', 'n')."
    ),
    ("belief_view", "n_goal"): Tolerance(
        atol=1e-6,
        rtol=4e-6,
        max_fraction=0.01,
        reason="The stored G, read as is: same as ('belief', 'goal').",
    ),
    ("belief_view", "n_visits"): Tolerance(
        atol=1e-6,
        rtol=4e-6,
        max_fraction=0.01,
        reason="The stored V, read as is: same as ('belief', 'visits').",
    ),
    ("belief_view", "floor_band"): Tolerance(
        rtol=16 * EPS32,
        reason="A view cell is ambiguous when its centre u = centre/r (in cells, computed in float64) "
        "lies within 16·eps32·(1 + |u|) of an integer: float32 evaluation of "
        "agent + R(ψ)·offset and of the division (a few ulps each) may then floor to the "
        "neighbouring cell. At most 1 % of the view cells of a batch may be ambiguous and "
        "differ (random yaws and positions make ~0.1 % of the cells ambiguous at 0.1 m).",
    ),
}


def tolerance(op: str, output: str) -> Tolerance:
    """The table entry for ``(op, output)``; a KeyError names the missing entry."""
    try:
        return TOLERANCES[(op, output)]
    except KeyError:
        raise KeyError(
            f"no conformance tolerance for ({op!r}, {output!r}); add it to conformance/tolerances.py"
        ) from None
