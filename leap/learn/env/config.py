"""Configuration of the navigation environment (SPEC §5–§9, §11).

One frozen dataclass, :class:`EnvConfig`, with a docstring line per field. Variants are made by
the factory functions :func:`default_config` (the paper's setting) and :func:`cpu_test_config`
(a few environments and a small image, for CPU tests), and by ``dataclasses.replace``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

from leap import constants as C
from leap.camera import Intrinsics

__all__ = ["ENV_LEGACY", "HISTORY_ACTIONS", "EnvConfig", "Variant", "cpu_test_config", "default_config"]


class Variant(enum.StrEnum):
    """Camera-control variant (§11)."""

    PASSIVE = "passive"
    """Gaze fixed at (pan, tilt) = (0, 0); the camera action is ignored."""
    SWEEP = "sweep"
    """Scripted sinusoidal sweep with random phases per episode; the camera action is ignored."""
    ACTIVE = "active"
    """Learned gaze (LEAP): the camera action drives the gimbal."""
    GT = "gt"
    """Learned gaze; the policy may also attend the GT tokens (an oracle). Same env as ACTIVE."""


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Everything the environment needs besides the tiles (defaults: the paper's setting)."""

    num_envs: int = 4096
    """Number N of environments stepped in lockstep."""
    variant: Variant = Variant.ACTIVE
    """Camera-control variant (§11); a plain string ('passive', 'sweep', ...) is accepted."""
    camera: Intrinsics = field(default_factory=Intrinsics)
    """Camera intrinsics (§7): the D435 by default; a smaller image for CPU runs."""
    dt: float = C.DT
    """Control period [s] (§6, 10 Hz)."""
    initial_difficulty: float = 1.0
    """Curriculum difficulty d_i every environment starts at (§5), in [0, 1]. An easy curriculum
    starts low (e.g. 0.1)."""
    curriculum_step: float = C.CURRICULUM_STEP
    """Difficulty change after a success (+) or a struggling failure (−) (§5)."""
    goal_height_range: tuple[float, float] = (0.5, 2.5)
    """Goal-marker centre height above the terrain at the goal cell, drawn U[lo, hi] per episode [m]
    (§7; the spec only says 'randomized'). lo = 0.5 m = the sphere radius: the marker touches the
    ground; hi = 2.5 m: it floats 2 m up, above a level gaze from close by (paper §Robustness)."""
    gt_height_clip: float = 2.0
    """GT-map heights relative to foot level are clipped to ±this [m]; cells outside the tile
    read −gt_height_clip (there is no terrain there: a drop)."""
    phi_ratio_clip: float = 2.0
    """The privileged φ(x_t)/φ(x0*) is clipped to [0, phi_ratio_clip]; +inf φ reads phi_ratio_clip."""
    sweep_pan_amplitude: float = C.PAN_LIMIT
    """Sweep pan amplitude [rad] (§11: 85°)."""
    sweep_pan_period: float = 12.0
    """Sweep pan period [s] (§11)."""
    sweep_tilt_offset: float = math.radians(-30.0)
    """Sweep tilt centre [rad] (§11: −30°)."""
    sweep_tilt_amplitude: float = math.radians(30.0)
    """Sweep tilt amplitude [rad] (§11: 30°, so tilt spans [−60°, 0°])."""
    sweep_tilt_period: float = 7.4
    """Sweep tilt period [s] (§11)."""
    history_action: str = "command"
    """What the robot state's action history holds (§9): 'command', the executed command after the
    tanh squash (v [m/s], ψ̇, pan rate, tilt rate [rad/s]; bounded, whatever the policy's σ), or
    'raw', the unbounded pre-squash action (configs pickled before this field load with 'raw')."""
    tile_sampling: str = "pool"
    """How a new episode picks its tile: 'pool', uniformly from the whole pool (every family
    mixed under one d_i per environment); 'family' (both training presets), environment i keeps the
    family i mod F of the pool's F families for every episode and draws the layout uniformly within
    it, so that each environment's d_i follows that family's competence (docs/environment.md "Tile
    sampling"). Pinned tiles (``NavEnv(tile_assignment=...)``, the evaluation protocols) override
    both and draw the rest of the episode as 'pool' does."""
    stall_timeout_s: float | None = None
    """Training-only truncation: an episode whose φ has not dropped below its best value for this
    long [s] ends as a timeout (bootstrapped, and a struggling failure for the curriculum). None:
    only the §5 time budget ends an episode (the paper's rule; evaluation always uses None)."""

    def __setstate__(self, state: dict) -> None:
        # A config pickled before a field existed gets the field's legacy value: an old checkpoint
        # evaluates in the environment it was trained in.
        object.__setattr__(self, "__dict__", {**ENV_LEGACY, **state})

    def __post_init__(self) -> None:
        if int(self.num_envs) < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {self.num_envs}")
        try:
            object.__setattr__(self, "variant", Variant(self.variant))
        except ValueError:
            raise ValueError(
                f"variant must be one of {[v.value for v in Variant]}, got {self.variant!r}"
            ) from None
        if not isinstance(self.camera, Intrinsics):
            raise TypeError(f"camera must be a leap.camera.Intrinsics, got {type(self.camera).__name__}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0 s, got {self.dt}")
        if not 0.0 <= self.initial_difficulty <= 1.0:
            raise ValueError(f"initial_difficulty must be in [0, 1], got {self.initial_difficulty}")
        if not 0.0 <= self.curriculum_step <= 1.0:
            raise ValueError(f"curriculum_step must be in [0, 1], got {self.curriculum_step}")
        lo, hi = self.goal_height_range
        if not C.GOAL_RADIUS <= lo <= hi:
            raise ValueError(
                f"goal_height_range must satisfy {C.GOAL_RADIUS} ≤ lo ≤ hi [m], got {self.goal_height_range}"
            )
        if not self.gt_height_clip > 0 or not self.phi_ratio_clip > 0:
            raise ValueError("gt_height_clip and phi_ratio_clip must be > 0")
        if not (self.sweep_pan_period > 0 and self.sweep_tilt_period > 0):
            raise ValueError("sweep periods must be > 0 s")
        if self.history_action not in HISTORY_ACTIONS:
            raise ValueError(f"history_action must be one of {HISTORY_ACTIONS}, got {self.history_action!r}")
        if self.tile_sampling not in TILE_SAMPLING:
            raise ValueError(f"tile_sampling must be one of {TILE_SAMPLING}, got {self.tile_sampling!r}")
        if self.stall_timeout_s is not None and not (
            math.isfinite(self.stall_timeout_s) and self.stall_timeout_s > self.dt
        ):
            raise ValueError(
                f"stall_timeout_s must be None or a finite time > dt [s], got {self.stall_timeout_s}"
            )


HISTORY_ACTIONS = ("command", "raw")
"""Values of :attr:`EnvConfig.history_action`."""
TILE_SAMPLING = ("pool", "family")
"""Values of :attr:`EnvConfig.tile_sampling`."""
ENV_LEGACY = {"history_action": "raw", "stall_timeout_s": None, "tile_sampling": "pool"}
"""Values of :class:`EnvConfig` fields for configs pickled before those fields existed."""


def default_config(**overrides) -> EnvConfig:
    """The paper's environment: 4096 envs, the 200 × 116 D435 image (§7, §10)."""
    return replace(EnvConfig(), **overrides)


def cpu_test_config(**overrides) -> EnvConfig:
    """A small environment for CPU tests and teaching runs: 4 envs, a 40 × 24 px image with the
    D435 field of view (same rays spread over fewer pixels)."""
    return replace(EnvConfig(num_envs=4, camera=Intrinsics(width=40, height=24)), **overrides)
