"""Scripted gaze of the passive and sweep variants (§11).

* passive: the gaze stays at (pan, tilt) = (0, 0); the camera action is ignored.
* sweep: pan(t) = 85°·sin(2πt/12 s + φ1), tilt(t) = −30° + 30°·sin(2πt/7.4 s + φ2), t the time
  since the episode start, φ1, φ2 ~ U[0, 2π) per episode. The gimbal starts each episode ON the
  trajectory (at its t = 0 point) and is driven at the rate (target(t + dt) − angle)/dt, clipped
  to ±0.9 rad/s. The formula's peak speeds are 0.78 (pan) and 0.44 (tilt) rad/s, so the rate limit
  never binds and the gimbal follows the formula exactly; it would only bind for faster custom
  periods.

Both give gimbal *rates* in place of the policy's camera action, so the gimbal integration and
its limits (``camera.integrate_gimbal``) stay the one path for every variant.
"""

from __future__ import annotations

import math

import torch

from leap import constants as C
from leap.learn.env.config import EnvConfig

__all__ = ["SweepGaze"]


class SweepGaze:
    """The sweep variant's scripted gimbal trajectory with per-episode random phases.

    Args:
        cfg: Environment config (sweep amplitudes, periods, dt).
        num_envs: N.
        device: Torch device.
    """

    def __init__(self, cfg: EnvConfig, num_envs: int, device: torch.device | str = "cpu") -> None:
        self.cfg = cfg
        self.phase = torch.zeros(num_envs, 2, dtype=torch.float32, device=device)
        """(φ1, φ2) per environment [rad], shape (N, 2)."""

    def target(self, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Scripted (pan, tilt) [rad] at episode time ``t`` [s], shape (N,) each."""
        c = self.cfg
        pan = c.sweep_pan_amplitude * torch.sin(2 * math.pi * t / c.sweep_pan_period + self.phase[:, 0])
        tilt = c.sweep_tilt_offset + c.sweep_tilt_amplitude * torch.sin(
            2 * math.pi * t / c.sweep_tilt_period + self.phase[:, 1]
        )
        return pan, tilt

    def resample(self, mask: torch.Tensor, generator: torch.Generator) -> None:
        """New phases U[0, 2π) for the environments in ``mask`` (N,) bool (draws for all N)."""
        new = 2 * math.pi * torch.rand(self.phase.shape, generator=generator, device=self.phase.device)
        self.phase = torch.where(mask[:, None], new, self.phase)

    def rates(self, pan: torch.Tensor, tilt: torch.Tensor, t_next: torch.Tensor) -> torch.Tensor:
        """Rates [rad/s], shape (N, 2), that move (pan, tilt) toward the target at ``t_next`` [s],
        rate-limited to ±0.9 rad/s."""
        tp, tt = self.target(t_next)
        dt = self.cfg.dt
        rates = torch.stack([(tp - pan) / dt, (tt - tilt) / dt], dim=-1)
        return rates.clamp(-C.GIMBAL_RATE_MAX, C.GIMBAL_RATE_MAX)
