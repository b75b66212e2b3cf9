"""A tiny fake of ``leap.learn.env.NavEnv``.

``FakeNavEnv`` has NavEnv's interface (observation entries and shapes, step outputs, in-place
reset, ``info`` keys, ``state_dict``) and a task PPO can learn quickly: the target speed is
robot-state entry 0 and the reward is −(a₀ − target)² (plus a goal-dependent term readable only
from the privileged vector, so the critic has something to use). Episodes end by success
(|a₀ − target| < 0.1, terminated) or after ``horizon`` steps (truncated).
"""

from __future__ import annotations

import math

import torch

from leap import constants as C
from leap.learn.policy import ACTION_DIM

SHAPES = {
    "robot": (C.ROBOT_STATE_DIM,),
    "privileged": (C.PRIVILEGED_DIM,),
    "bm_fine": (5, 32, 32),
    "bm_coarse": (5, 32, 32),
    "gt_fine": (2, 32, 32),
    "gt_coarse": (2, 32, 32),
}


class FakeNavEnv:
    """A deterministic (given its seed) stand-in for NavEnv with full state in ``state_dict``."""

    action_dim = ACTION_DIM

    def __init__(
        self,
        num_envs: int = 4,
        *,
        device: str = "cpu",
        seed: int = 0,
        horizon: int = 5,
        nan_reward_at: int | None = None,
    ) -> None:
        self.num_envs, self.device, self.horizon = num_envs, torch.device(device), horizon
        self.observation_shapes = dict(SHAPES)
        self.nan_reward_at = nan_reward_at  # global step count at which a NaN reward is emitted
        self.gen = torch.Generator().manual_seed(seed)
        self.target = torch.zeros(num_envs)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self.ret = torch.zeros(num_envs)
        self.difficulty = torch.full((num_envs,), 0.1)
        self.steps = 0

    def _draw(self, mask: torch.Tensor) -> None:
        self.target[mask] = torch.rand(int(mask.sum()), generator=self.gen) * 2 - 1
        self.t[mask] = 0
        self.ret[mask] = 0

    def _obs(self) -> dict[str, torch.Tensor]:
        n = self.num_envs
        obs = {k: torch.zeros(n, *s) for k, s in SHAPES.items()}
        obs["robot"][:, 0] = self.target
        obs["robot"][:, 1] = self.t.float() / self.horizon
        obs["privileged"][:, 0] = self.target.abs()
        obs["bm_fine"][:, 1] = 1.0  # σ̂ of an unobserved cell
        obs["bm_coarse"][:, 1] = 1.0
        obs["gt_fine"][:, 0] = self.target[:, None, None]
        return {k: v.to(self.device) for k, v in obs.items()}

    def reset(self) -> dict[str, torch.Tensor]:
        self._draw(torch.ones(self.num_envs, dtype=torch.bool))
        return self._obs()

    def step(self, actions: torch.Tensor):
        if actions.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {tuple(actions.shape)}")
        a = actions.detach().cpu().float()
        err = (a[:, 0] - self.target).abs()
        reward = -err.square() - 0.1 * self.target.abs()
        self.steps += 1
        if self.nan_reward_at is not None and self.steps == self.nan_reward_at:
            reward[0] = math.nan
        self.t += 1
        self.ret += reward
        success = err < 0.1
        terminated = success
        truncated = (self.t >= self.horizon) & ~terminated
        done = terminated | truncated
        info = {
            "final_obs": self._obs(),
            "success": success.to(self.device),
            "fall": torch.zeros(self.num_envs, dtype=torch.bool, device=self.device),
            "timeout": truncated.to(self.device),
            "out_of_tile": torch.zeros(self.num_envs, dtype=torch.bool, device=self.device),
            "difficulty": self.difficulty.to(self.device),
            "episode_length": self.t.clone().to(self.device),
            "episode_return": self.ret.clone().to(self.device),
        }
        self.difficulty = (self.difficulty + 0.05 * success.float()).clamp(0, 1)
        self._draw(done)
        return (
            self._obs(),
            reward.to(self.device),
            terminated.to(self.device),
            truncated.to(self.device),
            info,
        )

    def state_dict(self, *, episodes: bool = True) -> dict:
        d = {"gen": self.gen.get_state(), "difficulty": self.difficulty.clone(), "steps": self.steps}
        if episodes:
            d |= {"target": self.target.clone(), "t": self.t.clone(), "ret": self.ret.clone()}
        return d

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])
        self.difficulty, self.steps = state["difficulty"].clone(), state["steps"]
        if "target" in state:
            self.target, self.t, self.ret = state["target"].clone(), state["t"].clone(), state["ret"].clone()


def fake_env_factory(cfg, device, env_seed, **kwargs):
    """An :data:`leap.learn.train.EnvFactory` building a :class:`FakeNavEnv` (picklable)."""
    return FakeNavEnv(cfg.num_envs, device=str(device), seed=env_seed, **kwargs)
