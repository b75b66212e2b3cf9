"""Rollout storage and generalised advantage estimation (SPEC §10, paper Table III).

Time-major buffers of shape (T, N, …) (T = rollout length, N = environments) are preallocated once
on the training device and overwritten every iteration.

Episode ends inside a rollout (§9):

* **termination** (success, fall): the value after the step is 0 — no bootstrap, and the GAE
  recursion is cut there;
* **truncation** (timeout): the episode was cut by the time budget, not by the MDP, so the
  return continues beyond it. The environment has already reset in place, so V(s_{t+1}) in the
  buffer belongs to the NEXT episode; we therefore fold the bootstrap into the reward,
  r_t ← r_t + γ·V(final_obs_t), and cut the recursion like a termination. A step that is both
  terminated and truncated counts as terminated (no bootstrap).
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch import Tensor


def compute_gae(
    rewards: Tensor,
    values: Tensor,
    dones: Tensor,
    last_values: Tensor,
    *,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation (Schulman et al. 2016) over a time-major rollout.

    For t = T−1 … 0, with m_t = 1 − done_t and V_T = ``last_values``::

        δ_t = r_t + γ·m_t·V_{t+1} − V_t          # TD error, no bootstrap across an episode end
        A_t = δ_t + γ·λ·m_t·A_{t+1}              # A_T = 0
        R_t = A_t + V_t                          # value target

    Truncation bootstraps must already be folded into ``rewards`` (module docstring).

    Args:
        rewards: Rewards r_t, shape (T, N), float32.
        values: Critic values V(s_t) at the observations the actions were taken in, shape (T, N).
        dones: Episode ended after step t (terminated or truncated), shape (T, N), bool.
        last_values: V(s_T) of the observation after the last step, shape (N,).
        gamma: Discount γ ∈ [0, 1].
        lam: GAE λ ∈ [0, 1].

    Returns:
        ``(advantages, returns)``, each shape (T, N), float32.
    """
    if rewards.ndim != 2:
        raise ValueError(f"rewards must have shape (T, N), got {tuple(rewards.shape)}")
    for name, x in (("values", values), ("dones", dones)):
        if x.shape != rewards.shape:
            raise ValueError(
                f"{name} must have shape {tuple(rewards.shape)} like rewards, got {tuple(x.shape)}"
            )
    if last_values.shape != rewards.shape[1:]:
        raise ValueError(f"last_values must have shape ({rewards.shape[1]},), got {tuple(last_values.shape)}")
    if not (0.0 <= gamma <= 1.0 and 0.0 <= lam <= 1.0):
        raise ValueError(f"gamma and lam must be in [0, 1], got gamma={gamma}, lam={lam}")
    not_done = 1.0 - dones.float()
    advantages = torch.empty_like(rewards)
    next_adv = torch.zeros_like(last_values)
    next_value = last_values
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * not_done[t] * next_value - values[t]
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    return advantages, advantages + values


class RolloutStorage:
    """Preallocated time-major rollout buffers (T, N, …) on one device.

    Args:
        num_steps: Rollout length T (64 in the paper).
        num_envs: Environments N on this process.
        obs_shapes: Per-environment shape of every observation entry, e.g. ``env.observation_shapes``.
        action_dim: Action size (4).
        device: Where the buffers live.
    """

    def __init__(
        self,
        *,
        num_steps: int,
        num_envs: int,
        obs_shapes: dict[str, tuple[int, ...]],
        action_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        if num_steps <= 0 or num_envs <= 0:
            raise ValueError(f"num_steps and num_envs must be > 0, got {num_steps}, {num_envs}")
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, torch.device(device)
        t, n, dev = num_steps, num_envs, self.device
        self.obs = {k: torch.zeros((t, n, *s), device=dev) for k, s in obs_shapes.items()}
        self.actions = torch.zeros(t, n, action_dim, device=dev)
        self.log_probs = torch.zeros(t, n, device=dev)
        self.values = torch.zeros(t, n, device=dev)
        self.rewards = torch.zeros(t, n, device=dev)
        self.dones = torch.zeros(t, n, dtype=torch.bool, device=dev)
        self.advantages = torch.zeros(t, n, device=dev)
        self.returns = torch.zeros(t, n, device=dev)
        self.step = 0

    def add_action(self, obs: dict[str, Tensor], actions: Tensor, log_probs: Tensor, values: Tensor) -> None:
        """Record what the policy saw and did at the current step (call BEFORE ``env.step``, which
        may overwrite the observation buffers in place).

        Args:
            obs: Observation the actions are taken in, entries (N, *shape).
            actions: Raw actions, shape (N, A).
            log_probs: log π(a|s) at collection, shape (N,).
            values: V(s) at collection, shape (N,).
        """
        if self.step >= self.num_steps:
            raise RuntimeError(f"storage is full ({self.num_steps} steps); call clear() first")
        t = self.step
        for k, buf in self.obs.items():
            buf[t].copy_(obs[k])
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)

    def add_outcome(
        self,
        rewards: Tensor,
        terminated: Tensor,
        truncated: Tensor,
        final_values: Tensor | None,
        *,
        gamma: float,
    ) -> None:
        """Record the outcome of the current step and advance to the next.

        Args:
            rewards: Rewards, shape (N,).
            terminated: Episode terminated (no bootstrap), shape (N,), bool.
            truncated: Episode truncated by time (bootstrap), shape (N,), bool.
            final_values: V(final_obs) per environment (entries of non-truncated environments are
                ignored, may be anything), shape (N,); None when no environment is truncated.
            gamma: Discount of the truncation bootstrap.
        """
        t = self.step
        r = rewards.float()
        if final_values is not None:
            boot = truncated & ~terminated
            # r_t += γ·V(final_obs_t) on truncated, not terminated, steps (§9: a timeout bootstraps).
            r = r + gamma * torch.where(boot, final_values.float(), torch.zeros_like(r))
        self.rewards[t].copy_(r)
        self.dones[t].copy_(terminated | truncated)
        self.step += 1

    def compute_returns(self, last_values: Tensor, *, gamma: float, lam: float) -> None:
        """Fill ``advantages`` and ``returns`` by :func:`compute_gae` (storage must be full)."""
        if self.step != self.num_steps:
            raise RuntimeError(f"storage holds {self.step}/{self.num_steps} steps; fill it first")
        adv, ret = compute_gae(self.rewards, self.values, self.dones, last_values, gamma=gamma, lam=lam)
        self.advantages.copy_(adv)
        self.returns.copy_(ret)

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0

    def minibatches(self, num_minibatches: int, generator: torch.Generator | None = None) -> Iterator[dict]:
        """Yield ``num_minibatches`` disjoint random minibatches covering the T·N samples once.

        Each minibatch is a dict: ``obs`` (dict of (B, *shape)), ``actions`` (B, A),
        ``log_probs``, ``values``, ``advantages``, ``returns`` (B,). Every sample is used exactly
        once per call: B = ⌈T·N / num_minibatches⌉ or one less when num_minibatches does not divide
        T·N (``torch.tensor_split`` of one permutation); the paper's 64 · 4096 / 64 divides exactly.

        Args:
            num_minibatches: How many minibatches; must not exceed T·N.
            generator: Torch generator for the permutation (on the CPU), for reproducibility.
        """
        for idx in self.minibatch_indices(num_minibatches, generator):
            yield self.gather(idx)

    def minibatch_indices(
        self, num_minibatches: int, generator: torch.Generator | None = None
    ) -> Iterator[Tensor]:
        """The flat sample indices of :meth:`minibatches`' minibatches, (B,) int64 on the device each."""
        total = self.num_steps * self.num_envs
        if not 0 < num_minibatches <= total:
            raise ValueError(f"num_minibatches must be in [1, {total}], got {num_minibatches}")
        perm = torch.randperm(total, generator=generator).to(self.device)
        yield from torch.tensor_split(perm, num_minibatches)

    def flat(self) -> dict:
        """Every buffer a minibatch reads, as (T·N, …) views (``obs`` a dict of them)."""
        return {
            "obs": {k: v.flatten(0, 1) for k, v in self.obs.items()},
            "actions": self.actions.flatten(0, 1),
            "log_probs": self.log_probs.flatten(0, 1),
            "values": self.values.flatten(0, 1),
            "advantages": self.advantages.flatten(0, 1),
            "returns": self.returns.flatten(0, 1),
        }

    def gather(self, idx: Tensor, out: dict | None = None) -> dict:
        """The minibatch of the flat sample indices ``idx`` (B,): fresh tensors, or written into
        ``out`` (a dict shaped like the result, e.g. an earlier result) and returned."""
        flat = self.flat()
        if out is None:
            batch = {k: v[idx] for k, v in flat.items() if k != "obs"}
            batch["obs"] = {k: v[idx] for k, v in flat["obs"].items()}
            return batch
        for k, v in flat.items():
            if k != "obs":
                torch.index_select(v, 0, idx, out=out[k])
        for k, v in flat["obs"].items():
            torch.index_select(v, 0, idx, out=out["obs"][k])
        return out
