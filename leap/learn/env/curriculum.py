"""Spawn-distance curriculum and episode time budget (§5).

Each environment i keeps a difficulty d_i ∈ [0, 1] placing its spawn on the tile's waypoint chain
at arc-length fraction d_i from the goal. After each finished episode: +step on success,
−step on a struggling failure (a fall — leaving the tile included — or a timeout with
φ(x_T) > 0.5·φ(x0)); a timeout with enough progress leaves d_i unchanged. Then clip to [0, 1].
"""

from __future__ import annotations

import math

import torch

from leap import constants as C

__all__ = ["Curriculum", "struggling", "time_budget", "time_budget_steps"]


def time_budget(phi0: torch.Tensor, phi_star: torch.Tensor) -> torch.Tensor:
    """Episode time budget T = 40 s + (150 s − 40 s)·φ(x0)/φ(x0*) [s] (§5).

    Args:
        phi0: φ at the spawn [m], shape (N,), float32, finite.
        phi_star: φ at the nominal spawn x0* [m], shape (N,), float32, > 0.

    Returns:
        T [s], shape (N,), float32.
    """
    return C.EPISODE_TIME_MIN + (C.EPISODE_TIME_MAX - C.EPISODE_TIME_MIN) * phi0 / phi_star


def time_budget_steps(phi0: torch.Tensor, phi_star: torch.Tensor, dt: float) -> torch.Tensor:
    """The budget in control steps: ceil(T/dt) (an episode times out after this many steps), (N,) int64."""
    steps = time_budget(phi0, phi_star).double() / dt
    return torch.ceil(steps - 1e-6).long()  # 1e-6: T/dt that is an integer up to rounding stays it


def struggling(
    *, fall: torch.Tensor, timeout: torch.Tensor, phi_end: torch.Tensor, phi0: torch.Tensor
) -> torch.Tensor:
    """Struggling failure (§5): a fall, or a timeout with φ(x_T) > 0.5·φ(x0). Shape (N,), bool."""
    return fall | (timeout & (phi_end > C.STRUGGLE_FRACTION * phi0))


class Curriculum:
    """Per-environment spawn difficulty d_i (§5).

    Args:
        num_envs: N ≥ 1.
        initial: Starting difficulty of every environment, in [0, 1].
        step: Change per update (§5: 0.05).
        device: Torch device of ``difficulty``.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        initial: float = 1.0,
        step: float = C.CURRICULUM_STEP,
        device: str | torch.device = "cpu",
    ) -> None:
        if not 0.0 <= initial <= 1.0 or not math.isfinite(initial):
            raise ValueError(f"initial must be in [0, 1], got {initial}")
        self.step = float(step)
        self.difficulty = torch.full((int(num_envs),), float(initial), dtype=torch.float32, device=device)
        """d_i, shape (N,), float32, in [0, 1]."""

    def update(self, done: torch.Tensor, *, success: torch.Tensor, struggle: torch.Tensor) -> None:
        """Apply the end-of-episode rule to the environments in ``done`` (in place).

        Args:
            done: Environments whose episode just ended, shape (N,), bool.
            success: Those that succeeded, shape (N,), bool.
            struggle: Those that failed while struggling (:func:`struggling`), shape (N,), bool.
        """
        delta = self.step * (success.float() - (struggle & ~success).float())
        self.difficulty = torch.where(done, (self.difficulty + delta).clamp(0.0, 1.0), self.difficulty)

    def state_dict(self) -> dict:
        return {"difficulty": self.difficulty.clone(), "step": self.step}

    def load_state_dict(self, d: dict) -> None:
        diff = torch.as_tensor(d["difficulty"], dtype=torch.float32)
        if diff.shape != self.difficulty.shape:
            raise ValueError(
                f"difficulty must have shape {tuple(self.difficulty.shape)}, got {tuple(diff.shape)}"
            )
        self.difficulty = diff.to(self.difficulty.device).clone()
        self.step = float(d["step"])
