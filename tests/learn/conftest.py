"""Shared fixtures of the learning tests: a tiny fake of ``leap.learn.env.NavEnv``.

``FakeNavEnv`` has NavEnv's interface (observation entries and shapes, step outputs, in-place
reset, ``info`` keys, ``state_dict``) and a task PPO can learn quickly: the target speed is
robot-state entry 0 and the reward is −(a₀ − target)² (plus a goal-dependent term readable only
from the privileged vector, so the critic has something to use). Episodes end by success
(|a₀ − target| < 0.1, terminated) or after ``horizon`` steps (truncated).
"""

from __future__ import annotations

import pytest
import torch

# The fake env lives in its own module so that spawned (multi-process) workers can unpickle it.
from fake_env import SHAPES, FakeNavEnv, fake_env_factory


@pytest.fixture(scope="module")
def heldout_tile_cache(tmp_path_factory):
    """A private tile cache ($LEAP_CACHE_DIR) for one test module: its tiles are solved once per module."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LEAP_CACHE_DIR", str(tmp_path_factory.mktemp("tiles")))
        yield


@pytest.fixture
def fake_env() -> FakeNavEnv:
    """Four fake environments, seed 0."""
    return FakeNavEnv(4, seed=0)


def _random_obs(batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random observations of the policy's shapes (counts non-negative)."""
    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.randn(batch, *s, generator=g) for k, s in SHAPES.items()}
    for k in ("bm_fine", "bm_coarse"):
        obs[k][:, 2:] = obs[k][:, 2:].abs() * 3
    return obs


@pytest.fixture
def obs_batch() -> dict[str, torch.Tensor]:
    """A batch of 3 random observations."""
    return _random_obs(3)


@pytest.fixture
def make_obs():
    """``make_obs(batch, seed)``: random observations of the policy's shapes."""
    return _random_obs


@pytest.fixture
def env_factory():
    """A picklable :data:`leap.learn.train.EnvFactory` of :class:`FakeNavEnv`."""
    return fake_env_factory
