"""The five procedural terrain families (§2): ``generate(family, seed) -> Tile``.

Each family module (:mod:`.islands`, :mod:`.crests`, :mod:`.pillars`, :mod:`.bridges`,
:mod:`.decoys`) lays its terrain out in metres from a random generator (a :class:`~.base.Plan`).
:func:`generate` then, for every family alike:

1. seeds ``numpy.random.default_rng`` from ``SeedSequence(seed, spawn_key=(crc32(family),
   attempt))`` — never Python's ``hash()`` — so a (family, seed) pair gives the same bytes on
   every machine and every run;
2. mirrors the layout about x = 8 m and/or y = 5 m at random;
3. injects random pits (§2) on open ground reachable from the spawn, each keeping ≥ 1 m of free
   ground to every other obstacle, so pits can never cut a route
   (:func:`leap.terrain.primitives.inject_pits`);
4. adds a smooth height jitter (±2.5 cm value noise on a 0.5 m lattice);
5. verifies on the fixed 0.1 m planning grid that the spawn and goal cells are feasible and
   connected (§3); if not, it redraws the whole layout with the next ``attempt`` — a
   deterministic retry, the same at every resolution;
6. rasterises the layout at the requested resolution (cell centres, §1) and draws the goal
   marker height.

All randomness is consumed before step 6, so the layout does not depend on the resolution:
r = 0.1 m gives the same terrain as r = 0.025 m, sampled more coarsely.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np
from scipy import ndimage

from leap import constants as C
from leap.terrain import cost
from leap.terrain.families import bridges, crests, decoys, islands, pillars
from leap.terrain.families.base import EXTENT, Plan
from leap.terrain.primitives import (
    Disk,
    Op,
    PitConfig,
    Shape,
    ValueNoise,
    cell_centres,
    evaluate,
    inject_pits,
    rasterise,
    value_noise,
)
from leap.terrain.tile import Tile

__all__ = [
    "FAMILY_SPECS",
    "GENERATOR_VERSION",
    "PLAN_RESOLUTION",
    "FamilySpec",
    "generate",
    "validate_request",
]

GENERATOR_VERSION = 1
"""Bumped whenever a layout changes for a given (family, seed); part of the tile-cache key."""

PLAN_RESOLUTION = 0.1
"""Grid [m] on which resolution-independent decisions (pit placement, the route check) are taken."""

JITTER_AMPLITUDE = 0.025
"""Height jitter: lattice values ~ U[−a, a] [m] (max slope ≈ 1.5·2a/0.5 m ≈ 0.15)."""
JITTER_CELL = 0.5
"""Height jitter lattice pitch [m]."""

GOAL_MARKER_HEIGHT = (0.7, 2.0)
"""Goal marker centre above the ground at the goal [m], uniform (the sphere's radius is 0.5 m,
so its bottom floats 0.2–1.5 m up; SPEC §7 only says "randomized height")."""

SPAWN_GOAL_KEEP_OUT = 1.0
"""Random pits keep at least this far (+ their margin) from the spawn and the goal [m]."""

MAX_ATTEMPTS = 16
"""Layout redraws before giving up (never reached by the training or held-out seeds tested)."""

PITS = PitConfig()
"""Random pit injection parameters shared by all families."""


@dataclass(frozen=True, kw_only=True)
class FamilySpec:
    """A terrain family and the properties its tests check (§2)."""

    name: str
    """Family name (``leap.constants.FAMILIES``)."""
    plan: Callable[[np.random.Generator], Plan]
    """Lays out one instance in metres (canonical frame)."""
    summary: str
    """One line describing the layout."""
    line_blocked: bool
    """The straight line spawn → goal crosses infeasible cells on every instance."""
    hidden_decks: tuple[str, ...]
    """Surfaces (crossing decks) that no ray of a level gaze from the spawn, heading to the goal,
    hits: no hit lands on their columns (top or wall)."""
    hidden_pits: tuple[str, ...]
    """Pits that no ray of that gaze looks into: no hit inside their footprint below the rim."""

    @property
    def hidden(self) -> tuple[str, ...]:
        """All features hidden from a level gaze at the spawn."""
        return self.hidden_decks + self.hidden_pits


def _spec(name: str, module: ModuleType) -> FamilySpec:
    return FamilySpec(
        name=name,
        plan=module.plan,
        summary=module.SUMMARY,
        line_blocked=module.LINE_BLOCKED,
        hidden_decks=tuple(module.HIDDEN_DECKS),
        hidden_pits=tuple(module.HIDDEN_PITS),
    )


FAMILY_SPECS: dict[str, FamilySpec] = {
    "islands": _spec("islands", islands),
    "crests": _spec("crests", crests),
    "pillars": _spec("pillars", pillars),
    "bridges": _spec("bridges", bridges),
    "decoys": _spec("decoys", decoys),
}
assert tuple(FAMILY_SPECS) == C.FAMILIES


def validate_request(family: str, seed: int, resolution: float) -> tuple[str, int, float]:
    """Check (family, seed, resolution) and return them normalised; raise ``ValueError``/``TypeError``."""
    if not isinstance(family, str) or family not in FAMILY_SPECS:
        raise ValueError(f"family must be one of {', '.join(C.FAMILIES)}; got {family!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    if seed < 0:
        raise ValueError(
            f"seed must be ≥ 0 (training 0..99, held-out {C.HELDOUT_SEED_OFFSET} + k), got {seed}"
        )
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating)):
        raise TypeError(f"resolution must be a number [m], got {type(resolution).__name__}")
    resolution = float(resolution)
    if not (math.isfinite(resolution) and 0 < resolution <= 0.5):
        raise ValueError(f"resolution must be in (0, 0.5] m, got {resolution}")
    for size in EXTENT:
        n = round(size / resolution)
        if abs(n * resolution - size) > 1e-9 * size:
            raise ValueError(
                f"resolution {resolution} m must divide the {EXTENT[0]:g} × {EXTENT[1]:g} m tile "
                f"into whole cells (e.g. 0.025, 0.05, 0.1, 0.2)"
            )
    return family, int(seed), resolution


def _rng(family: str, seed: int, attempt: int) -> np.random.Generator:
    key = zlib.crc32(family.encode("ascii"))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key, attempt)))


def _connected(feasible: np.ndarray, a: tuple[float, float], b: tuple[float, float], r: float) -> bool:
    """Spawn and goal cells feasible and in one 8-connected component of the feasible cells."""
    labels, _ = ndimage.label(feasible, structure=np.ones((3, 3), bool))
    la = labels[int(a[1] / r), int(a[0] / r)]
    lb = labels[int(b[1] / r), int(b[0] / r)]
    return bool(la) and la == lb


@dataclass(frozen=True, kw_only=True)
class _Draft:
    """One candidate instance: the mirrored plan, its random pits, the jitter and the marker offset."""

    plan: Plan
    pits: list[Op]
    noise: ValueNoise
    marker: float
    flips: tuple[bool, bool]

    @property
    def ops(self) -> list[Op]:
        return self.plan.ops + self.pits

    def heights(self, resolution: float) -> np.ndarray:
        """Heights [m] at ``resolution``, shape (H, W), float32: the layout plus the jitter."""
        xs, ys = cell_centres(EXTENT, resolution)
        return (rasterise(self.ops, EXTENT, resolution) + self.noise(xs, ys)).astype(np.float32)

    def height_at(self, xy: tuple[float, float]) -> float:
        """The layout's ground height [m] at one point (not a cell lookup)."""
        x, y = np.array([xy[0]]), np.array([xy[1]])
        return float(evaluate(self.ops, x, y)[0, 0] + self.noise(x, y)[0, 0])


def _draft(spec: FamilySpec, seed: int, attempt: int) -> _Draft:
    """Draw one candidate instance; consumes all of the attempt's randomness."""
    rng = _rng(spec.name, seed, attempt)
    flip_x, flip_y = bool(rng.random() < 0.5), bool(rng.random() < 0.5)
    plan = spec.plan(rng).flipped(flip_x, flip_y)
    plan_h = rasterise(plan.ops, EXTENT, PLAN_RESOLUTION)
    keep_out: list[Shape] = [*plan.keep_out]
    keep_out += [_disk(plan.spawn, SPAWN_GOAL_KEEP_OUT), _disk(plan.goal, SPAWN_GOAL_KEEP_OUT)]
    # Pits go only on ground the agent can walk to: everything outside the spawn's component of
    # traversable cells (moat and chasm floors, platform and pillar tops) counts as blocked.
    blocked = cost.untraversable(plan_h, dh_max=C.DH_MAX)
    labels, _ = ndimage.label(~blocked, structure=np.ones((3, 3), bool))
    sx, sy = plan.spawn
    blocked |= labels != labels[int(sy / PLAN_RESOLUTION), int(sx / PLAN_RESOLUTION)]
    pits = inject_pits(rng, plan_h, blocked, PLAN_RESOLUTION, PITS, keep_out=keep_out)
    noise = value_noise(rng, EXTENT, amplitude=JITTER_AMPLITUDE, cell=JITTER_CELL)
    marker = float(rng.uniform(*GOAL_MARKER_HEIGHT))
    return _Draft(plan=plan, pits=pits, noise=noise, marker=marker, flips=(flip_x, flip_y))


def _disk(xy: tuple[float, float], radius: float) -> Shape:
    return Disk(cx=xy[0], cy=xy[1], radius=radius)


def generate(family: str, seed: int, *, resolution: float = C.TILE_RESOLUTION) -> Tile:
    """Generate one terrain instance (§2): a pure function of (family, seed).

    Args:
        family: One of ``leap.constants.FAMILIES``: 'islands', 'crests', 'pillars', 'bridges',
            'decoys'.
        seed: Instance seed ≥ 0 (training: ``leap.constants.TRAIN_SEEDS``; held-out:
            ``HELDOUT_SEED_OFFSET + k``).
        resolution: Cell size r [m] dividing the 16 × 10 m tile into whole cells
            (0.025 → heights of shape (400, 640)).

    Returns:
        The :class:`~leap.terrain.tile.Tile`; bit-identical for the same arguments on every machine.

    Raises:
        ValueError/TypeError: for an unknown family, a negative or non-integer seed, or a
            resolution that does not divide the tile.
        RuntimeError: if no attempt yields a connected layout (a generator bug).
    """
    family, seed, resolution = validate_request(family, seed, resolution)
    spec = FAMILY_SPECS[family]
    for attempt in range(MAX_ATTEMPTS):
        draft = _draft(spec, seed, attempt)
        check = draft.heights(PLAN_RESOLUTION)
        feasible = cost.feasible_mask(check, resolution=PLAN_RESOLUTION)
        if _connected(feasible, draft.plan.spawn, draft.plan.goal, PLAN_RESOLUTION):
            break
    else:
        raise RuntimeError(f"{family} seed {seed}: no connected layout in {MAX_ATTEMPTS} attempts")

    heights = check if resolution == PLAN_RESOLUTION else draft.heights(resolution)
    plan = draft.plan
    (sx, sy), (gx, gy) = plan.spawn, plan.goal
    features = {
        k: ([s.to_json() for s in v] if isinstance(v, list) else v.to_json())
        for k, v in plan.features.items()
    }
    features["random_pits"] = [op.shape.to_json() for op in draft.pits]
    features["notes"] = {
        **plan.notes,
        "attempt": attempt,
        "mirrored_x": draft.flips[0],
        "mirrored_y": draft.flips[1],
    }
    return Tile(
        family=family,
        seed=seed,
        resolution=resolution,
        heights=heights,
        spawn_xy=(sx, sy),
        spawn_yaw=math.atan2(gy - sy, gx - sx),
        goal_xy=(gx, gy),
        goal_z=draft.height_at(plan.goal) + draft.marker,
        features=features,
    )
