"""A scripted, privileged sanity baseline for the evaluation pipeline (SPEC §5, §11, §12).

The **chain planner** needs no training: it drives the body along the tile's waypoint chain —
the descent path of the *true* cost-to-go φ (§5), which no learned policy ever sees — with a
pure-pursuit steering law, and points the camera with one of three gaze modes:

* ``passive`` / ``sweep``: the environment's own scripted gaze (§11); the planner sends zero
  camera rates, which those variants ignore anyway;
* ``active``: a "look where you go" heuristic — pan and tilt toward the chain point
  ``look_ahead`` metres further along the path (its terrain height included), rate-limited by the
  gimbal (±0.9 rad/s).

Because the body never reads the camera, the planner's *body* trajectories, and so its success,
fall and timeout rates, do not depend on the gaze mode (the environment's randomness for the
body is separate from the camera, docs/environment.md); only what the belief maps see changes.
Its table therefore checks the pipeline (tiles, spawns, terminations, bookkeeping, figures) and
is **never** a LEAP result: it is always reported under the name ``planner-<gaze>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from leap import constants as C
from leap.learn.env.config import Variant

__all__ = ["PLANNER_PREFIX", "ChainPlanner", "PlannerConfig", "inverse_squash"]

PLANNER_PREFIX = "planner-"
"""Every planner row in a table is named ``planner-<gaze>`` (a baseline, never LEAP)."""

_LO = (C.V_MIN, -C.YAW_RATE_MAX, -C.GIMBAL_RATE_MAX, -C.GIMBAL_RATE_MAX)
_HI = (C.V_MAX, C.YAW_RATE_MAX, C.GIMBAL_RATE_MAX, C.GIMBAL_RATE_MAX)
_SATURATION = 0.999
"""|tanh| is clipped to this before atanh, so a saturated command maps to a finite raw action
(atanh(0.999) ≈ 3.8)."""


def inverse_squash(command: torch.Tensor) -> torch.Tensor:
    """Raw actions whose affine-tanh squash (``leap.learn.env.dynamics.squash_actions``) is ``command``.

    raw_c = atanh(clip(2·(cmd_c − lo_c)/(hi_c − lo_c) − 1, ±0.999)); commands outside the ranges
    (v ∈ [−0.3, 1.5] m/s, |ψ̇| ≤ 1.5 rad/s, |pan/tilt rate| ≤ 0.9 rad/s, §6) saturate.

    Args:
        command: (v [m/s], ψ̇ [rad/s], pan rate [rad/s], tilt rate [rad/s]), shape (N, 4), float32.

    Returns:
        Raw actions, shape (N, 4), float32, finite.
    """
    if command.ndim != 2 or command.shape[1] != 4:
        raise ValueError(f"command must have shape (N, 4), got {tuple(command.shape)}")
    lo, hi = command.new_tensor(_LO), command.new_tensor(_HI)
    u = (2.0 * (command - lo) / (hi - lo) - 1.0).clamp(-_SATURATION, _SATURATION)
    return torch.atanh(u)


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    """Angle wrapped to [−π, π) [rad]."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Gains of the chain planner (chosen by hand on the held-out tiles at 0.1 m; docs/evaluation.md)."""

    gaze: Variant = Variant.PASSIVE
    """Gaze mode: 'passive', 'sweep' (the environment's scripts) or 'active' (look where you go)."""
    lookahead: float = 0.25
    """Pure-pursuit target: the chain point this far [m] (arc length) past the nearest one."""
    heading_gain: float = 2.5
    """Yaw-rate command per radian of heading error [1/s] (saturates at 1.5 rad/s)."""
    speed: float = 0.8
    """Forward speed command when aligned with the target [m/s] (≤ 1.5; the episode's speed
    factor U[0.5, 1] scales it further)."""
    turn_in_place: float = 0.5
    """Heading error [rad] at and beyond which the planner stops and turns in place; the speed
    falls linearly from ``speed`` at zero error to 0 at this error."""
    search_window: float = 1.5
    """Progress along the chain is searched within [s − 0.2 m, s + this] of the last progress s [m],
    so a chain that folds back near itself never makes the planner jump ahead."""
    look_ahead: float = 1.5
    """Active gaze: look at the chain point this far [m] ahead (its terrain height included)."""
    caution_radius: float = 0.3
    """Near infeasible ground — any of 8 points on a circle of this radius [m] around the body
    centre is infeasible (narrow crossings, edges) — the speed is scaled by ``caution_speed``."""
    caution_speed: float = 0.5
    """Speed factor near infeasible ground, in (0, 1]."""

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "gaze", Variant(self.gaze))
        except ValueError:
            raise ValueError(f"gaze must be one of passive, sweep, active; got {self.gaze!r}") from None
        if self.gaze is Variant.GT:
            raise ValueError("gaze must be one of passive, sweep, active; 'gt' is a learned oracle")
        for name in (
            "lookahead",
            "heading_gain",
            "speed",
            "turn_in_place",
            "search_window",
            "look_ahead",
            "caution_radius",
            "caution_speed",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if self.caution_speed > 1.0:
            raise ValueError(f"caution_speed must be in (0, 1], got {self.caution_speed}")
        if self.speed > C.V_MAX:
            raise ValueError(f"speed must be ≤ {C.V_MAX} m/s, got {self.speed}")


class ChainPlanner:
    """Privileged pure-pursuit along the true φ's waypoint chain, with a gaze mode (module docstring).

    The planner reads the environment's state (``env.pool``, ``env.tile``, ``env.xy``, ``env.yaw``,
    ``env.z``, ``env.pan``, ``env.tilt``): it is privileged by construction.

    Args:
        config: Gains and the gaze mode.
    """

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = config or PlannerConfig()
        self.progress: torch.Tensor | None = None
        """Arc length from the chain start reached so far, per environment [m], shape (N,)."""

    @property
    def name(self) -> str:
        """Table name, ``planner-<gaze>``."""
        return f"{PLANNER_PREFIX}{self.config.gaze.value}"

    @property
    def variant(self) -> Variant:
        """The environment variant the planner runs in (its gaze mode)."""
        return self.config.gaze

    # -- chain geometry -------------------------------------------------------------------------
    @staticmethod
    def _point_at(env, arc: torch.Tensor) -> torch.Tensor:
        """Chain point at arc length ``arc`` [m] from the start (clamped to the chain), (N, 2)."""
        pool = env.pool
        arcs = pool.chain_arclength[env.tile]  # (N, K)
        pts = pool.chain_points[env.tile]  # (N, K, 2)
        s = torch.minimum(arc, arcs[:, -1]).clamp_min(0.0)
        hi = torch.searchsorted(arcs.contiguous(), s[:, None].contiguous(), right=True)[:, 0]
        hi = hi.clamp(1, arcs.shape[1] - 1)
        lo = hi - 1
        a0, a1 = arcs.gather(1, lo[:, None])[:, 0], arcs.gather(1, hi[:, None])[:, 0]
        w = torch.where(a1 > a0, (s - a0) / (a1 - a0).clamp_min(1e-12), torch.ones_like(s)).clamp(0, 1)
        p0 = pts.gather(1, lo[:, None, None].expand(-1, 1, 2))[:, 0]
        p1 = pts.gather(1, hi[:, None, None].expand(-1, 1, 2))[:, 0]
        return p0 + w[:, None] * (p1 - p0)

    def _nearest_arc(self, env, window: torch.Tensor | None) -> torch.Tensor:
        """Arc length of the chain point nearest to the agent, within ``window`` (lo, hi) if given."""
        pool = env.pool
        arcs = pool.chain_arclength[env.tile]
        pts = pool.chain_points[env.tile]
        dist = (pts - env.xy[:, None, :]).norm(dim=-1)  # (N, K)
        if window is not None:
            lo, hi = window
            outside = (arcs < lo[:, None]) | (arcs > hi[:, None])
            dist = torch.where(outside, torch.full_like(dist, float("inf")), dist)
        k = dist.argmin(dim=1)
        return arcs.gather(1, k[:, None])[:, 0]

    # -- controller interface -------------------------------------------------------------------
    def reset(self, env, mask: torch.Tensor) -> None:
        """Forget the progress of the environments in ``mask`` (N,) bool, which start new episodes."""
        if self.progress is None or self.progress.shape[0] != env.num_envs:
            self.progress = torch.zeros(env.num_envs, dtype=torch.float32, device=env.device)
            mask = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
        start = self._nearest_arc(env, None)  # the spawn lies on the chain (§5)
        self.progress = torch.where(mask, start, self.progress)

    @torch.no_grad()
    def act(self, env, obs: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        """Raw actions for every environment, shape (N, 4), float32 (``obs`` is not used).

        Body: pure pursuit of the chain point ``lookahead`` past the nearest one; ψ̇ = gain·error,
        v = speed·max(0, 1 − |error|/turn_in_place). Camera (active gaze only): rates that move
        (pan, tilt) toward the chain point ``look_ahead`` ahead, at most 0.9 rad/s.
        """
        if self.progress is None or self.progress.shape[0] != env.num_envs:
            raise RuntimeError("call reset(env, mask) after env.reset() before act()")
        cfg = self.config
        s = self._nearest_arc(env, (self.progress - 0.2, self.progress + cfg.search_window))
        self.progress = torch.maximum(self.progress, s)
        target = self._point_at(env, self.progress + cfg.lookahead)
        delta = target - env.xy
        err = _wrap(torch.atan2(delta[:, 1], delta[:, 0]) - env.yaw)
        yaw_rate = (cfg.heading_gain * err).clamp(-C.YAW_RATE_MAX, C.YAW_RATE_MAX)
        speed = cfg.speed * (1.0 - err.abs() / cfg.turn_in_place).clamp_min(0.0)
        speed = torch.where(self._near_infeasible(env), cfg.caution_speed * speed, speed)
        rates = torch.zeros(env.num_envs, 2, dtype=torch.float32, device=env.device)
        if cfg.gaze is Variant.ACTIVE:
            rates = self._look_rates(env)
        command = torch.cat([speed[:, None], yaw_rate[:, None], rates], dim=1)
        return inverse_squash(command)

    def _near_infeasible(self, env) -> torch.Tensor:
        """Whether any of 8 points at ``caution_radius`` around each agent is infeasible, (N,) bool."""
        ang = torch.arange(8, dtype=torch.float32, device=env.device) * (math.pi / 4)
        ring = torch.stack([torch.cos(ang), torch.sin(ang)], dim=1) * self.config.caution_radius  # (8, 2)
        pts = env.xy[:, None, :] + ring[None]  # (N, 8, 2)
        return ~env.pool.feasible_at(env.tile, pts).all(dim=1)

    def _look_rates(self, env) -> torch.Tensor:
        """Gimbal rates [rad/s], (N, 2), toward the chain point ``look_ahead`` ahead (look where you go)."""
        cfg = self.config
        p = self._point_at(env, self.progress + cfg.look_ahead)
        delta = p - env.xy
        pan_target = _wrap(torch.atan2(delta[:, 1], delta[:, 0]) - env.yaw).clamp(-C.PAN_LIMIT, C.PAN_LIMIT)
        h = env.pool.height_at(env.tile, p, outside=0.0)
        eye_z = env.z + C.CAMERA_OFFSET[2]
        dist = delta.norm(dim=1).clamp_min(0.3)
        tilt_target = torch.atan2(h - eye_z, dist).clamp(-C.TILT_LIMIT, C.TILT_LIMIT)
        rates = torch.stack(
            [(pan_target - env.pan) / env.cfg.dt, (tilt_target - env.tilt) / env.cfg.dt], dim=1
        )
        return rates.clamp(-C.GIMBAL_RATE_MAX, C.GIMBAL_RATE_MAX)
