"""Every number the specification pins, in one place (SI units: m, s, rad).

Kernels never hard-code these: they are passed in as arguments, so the NumPy reference and the
accelerated backends cannot drift apart. Section numbers (§) refer to ``docs/spec.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

# §1 Conventions -------------------------------------------------------------------------------
TILE_SIZE_X: Final = 16.0
"""Tile extent along world x [m]."""
TILE_SIZE_Y: Final = 10.0
"""Tile extent along world y [m]."""
TILE_RESOLUTION: Final = 0.025
"""Native heightmap resolution r [m/cell]; a tile is (H, W) = (400, 640)."""

# §3 Feasibility --------------------------------------------------------------------------------
DH_MAX: Final = 0.4
"""Largest traversable height range over a 3 × 3 neighbourhood, and largest step [m]."""
FOOTPRINT_RADIUS: Final = 0.15
"""Body footprint radius used to dilate the untraversable mask [m]."""

# §4 Cost-to-go ---------------------------------------------------------------------------------
W_H: Final = 0.5
"""Slope weight w_h in c(x, d) = a(x) + w_h (∇h·d)²."""
W_C: Final = 10.0
"""Clearance weight w_c in a(x) = 1 + w_c max(0, δ − d_c)²."""
CLEARANCE_CUTOFF: Final = 0.575
"""Clearance cut-off δ [m]."""
EIKONAL_SAMPLES: Final = 9
"""Samples K of the interpolation parameter t on each of the 8 triangle edges."""
EIKONAL_TOL: Final = 1e-5
"""Jacobi stops when max |Δφ| < tol [m]."""
EIKONAL_SENTINEL: Final = 1e9
"""Large finite stand-in for +inf inside kernels ((1 − t)·inf at t = 1 would be NaN)."""
R_GOAL: Final = 0.5
"""Success radius, measured in φ (geodesic) [m]."""

# §5 Waypoint chain and curriculum ---------------------------------------------------------------
CHAIN_STEP: Final = 0.1
"""Largest step of the waypoint-chain descent [m]."""
CURRICULUM_STEP: Final = 0.05
"""Difficulty change after a success (+) or a struggling failure (−)."""
STRUGGLE_FRACTION: Final = 0.5
"""A timeout is struggling when φ(x_T) > STRUGGLE_FRACTION · φ(x0)."""
EPISODE_TIME_MIN: Final = 40.0
"""Episode time budget at φ(x0) = 0 [s]."""
EPISODE_TIME_MAX: Final = 150.0
"""Episode time budget at φ(x0) = φ(x0*) [s]."""

# §6 Body, actuation, dynamics -------------------------------------------------------------------
DT: Final = 0.1
"""Control period [s] (10 Hz)."""
V_MIN: Final = -0.3
V_MAX: Final = 1.5
"""Forward speed range [m/s]."""
YAW_RATE_MAX: Final = 1.5
"""|ψ̇| bound [rad/s]."""
GIMBAL_RATE_MAX: Final = 0.9
"""|pan rate|, |tilt rate| bound [rad/s]."""
ACTUATION_SCALE_RANGE: Final = (0.5, 1.0)
"""Per-episode factors scaling max forward speed and max yaw rate."""
BODY_EMA_RANGE: Final = (0.15, 0.45)
"""Per-episode body EMA coefficient α ~ U[lo, hi]."""
BLOCK_RADIUS: Final = 0.2
"""Cells within this radius of a sub-step target block it when too high [m]."""
PAN_LIMIT: Final = math.radians(85.0)
"""Pan range ±85° (positive = left) [rad]."""
TILT_LIMIT: Final = math.radians(60.0)
"""Tilt range ±60° (negative = looking down) [rad]."""
CAMERA_OFFSET: Final = (0.3, 0.0, 0.4)
"""Camera position in the body frame: 0.3 m ahead, 0.4 m above the body centre [m]."""

# §7 Camera and raycast --------------------------------------------------------------------------
CAMERA_WIDTH: Final = 200
CAMERA_HEIGHT: Final = 116
"""Image size [px]."""
CAMERA_HFOV: Final = math.radians(87.0)
CAMERA_VFOV: Final = math.radians(58.0)
"""Fields of view [rad]; fx = (W/2)/tan(hfov/2) ≈ 105.38, fy ≈ 104.63."""
CAMERA_MAX_RANGE: Final = 10.0
"""Depth clip [m]."""
DEPTH_NOISE_COEF: Final = 0.004
"""Range noise σ = coef · z² [m], added to z-depth outside the raycast op."""
GOAL_RADIUS: Final = 0.5
"""Goal marker sphere radius [m]."""
GRAZING_EPS: Final = 1e-6
"""Rays passing within this distance of a column edge are 'grazing' (§7 tolerance) [m]."""


# §8 Belief maps ---------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class BeliefScale:
    """One belief-map scale (§8)."""

    resolution: float
    """Cell size [m]."""
    decay: float
    """Per-step decay α of all five statistics."""
    diffusion: float = 0.01
    """Isotropic diffusion λ of n, S1, S2 (one 5-point Laplacian step)."""
    grid: int = 48
    """Side L of the stored world-aligned grid [cells]; L ≥ 46 so a rotated view fits."""
    view: int = 32
    """Side of the yaw-aligned view [cells]."""

    def __post_init__(self) -> None:
        if not self.resolution > 0:
            raise ValueError(f"resolution must be > 0 m, got {self.resolution}")
        if not 0.0 < self.decay <= 1.0:
            raise ValueError(f"decay must be in (0, 1], got {self.decay}")
        if not 0.0 <= self.diffusion <= 0.25:
            raise ValueError(f"diffusion must be in [0, 0.25] (stability of Δ₄), got {self.diffusion}")
        if self.grid < math.ceil(self.view * math.sqrt(2)) + 1:
            raise ValueError(
                f"grid must be ≥ ceil(view·√2) + 1 = {math.ceil(self.view * math.sqrt(2)) + 1} "
                f"so any rotated view fits, got {self.grid}"
            )


FINE: Final = BeliefScale(resolution=0.1, decay=0.93)
"""Fine belief map: 0.1 m cells, α = 0.93 (3.2 m view)."""
COARSE: Final = BeliefScale(resolution=0.6, decay=0.99)
"""Coarse belief map: 0.6 m cells, α = 0.99 (19.2 m view)."""
BELIEF_PRIOR_SIGMA: Final = 1.0
"""Prior σ0 of flat ground at foot level [m]."""
BELIEF_PRIOR_WEIGHT: Final = 1.0
"""Prior weight κ0 (pseudo-observations)."""
BELIEF_CHANNELS: Final = ("mu", "sigma", "n_hits", "n_goal", "n_visits")
"""Exposed view channels (μ̂, σ̂, n_c, n_g, n_v)."""
BELIEF_STATS: Final = ("n", "s1", "s2", "goal", "visits")
"""Stored per-cell statistics (n, S1 = Σz, S2 = Σz², G, V)."""

# §9 Reward --------------------------------------------------------------------------------------
FALL_PENALTY: Final = 2.5
TIME_COST: Final = 0.002
ROBOT_STATE_DIM: Final = 33
PRIVILEGED_DIM: Final = 110

# §2 Terrain families ----------------------------------------------------------------------------
FAMILIES: Final = ("islands", "crests", "pillars", "bridges", "decoys")
"""The five procedural terrain families, in the paper's order."""
TRAIN_SEEDS: Final = range(0, 100)
"""Seeds of training instances (per family)."""
HELDOUT_SEED_OFFSET: Final = 1_000_000
"""Held-out evaluation uses seeds HELDOUT_SEED_OFFSET + k, disjoint from TRAIN_SEEDS."""

# §12 Full-body evaluation and §13 locomotion policy (π_loco) ------------------------------------
LOCO_FALL_TILT: Final = math.radians(60.0)
"""Go2 fall: base tilted more than 60° from upright (§12) [rad]."""
LOCO_FALL_CONTACT_FRACTION: Final = 0.25
"""Go2 fall: base–ground contact force above this fraction of the body weight (§12)."""
LOCO_CONTROL_HZ: Final = 50.0
"""π_loco joint-position targets rate (§13) [Hz]."""
LOCO_CRITIC_SCAN_SHAPE: Final = (17, 8)
"""Critic height-scan grid (along x, along y), 1.6 m × 0.7 m (§13)."""
LOCO_CRITIC_SCAN_SPACING: Final = 0.1
"""Critic height-scan spacing (§13) [m]."""
LOCO_ACTOR_SCAN_POINTS: Final = 19
"""Points of the actor's T-shaped height scan (§13)."""
LOCO_SCAN_GT_RADIUS: Final = 1.0
"""Full-body evaluation: π_loco's height-scan points within this distance of the episode's spawn
read ground truth instead of the fine belief map (§12) [m]."""
GRAVITY: Final = 9.81
"""|g| of the full-body simulation [m/s²] (MuJoCo's default gravity)."""
