"""Reward terms and termination conditions (§9). They read φ and the body position only — never
the camera state or the camera action.

r_t = (φ(x_{t−1}) − φ(x_t))/φ(x0*) + 1[φ(x_t) < 0.5] − 2.5·1[fall] − 0.002,

with the progress (shaping) term 0 on a step whose φ is +inf (a fall). Potential-based: over an
episode that never falls the progress terms telescope to (φ(x0) − φ(x_T))/φ(x0*).
"""

from __future__ import annotations

import torch

from leap import constants as C

__all__ = ["progress", "reward", "success"]


def progress(phi_prev: torch.Tensor, phi: torch.Tensor, phi_star: torch.Tensor) -> torch.Tensor:
    """Shaping (φ(x_{t−1}) − φ(x_t))/φ(x0*), 0 where either φ is +inf. Shape (N,), float32.

    Args:
        phi_prev: φ(x_{t−1}) [m], shape (N,).
        phi: φ(x_t) [m], shape (N,).
        phi_star: φ(x0*) [m], shape (N,), > 0.
    """
    ok = torch.isfinite(phi_prev) & torch.isfinite(phi)
    diff = torch.where(ok, phi_prev - phi, torch.zeros_like(phi))
    return diff / phi_star


def success(phi: torch.Tensor) -> torch.Tensor:
    """Success: φ(x_t) < r_goal = 0.5 m (geodesic, §4). Shape (N,), bool."""
    return phi < C.R_GOAL


def reward(
    phi_prev: torch.Tensor, phi: torch.Tensor, phi_star: torch.Tensor, fall: torch.Tensor
) -> torch.Tensor:
    """Total step reward (§9), shape (N,), float32.

    Args:
        phi_prev: φ(x_{t−1}) [m], shape (N,).
        phi: φ(x_t) [m], shape (N,) (+inf after a fall).
        phi_star: φ(x0*) [m], shape (N,).
        fall: Fall this step (leaving the tile included), shape (N,), bool.
    """
    return (
        progress(phi_prev, phi, phi_star) + success(phi).float() - C.FALL_PENALTY * fall.float() - C.TIME_COST
    )
