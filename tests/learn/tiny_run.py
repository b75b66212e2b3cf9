"""The tiny training run the learning tests share (a module, so any test file can import it)."""

from __future__ import annotations

from dataclasses import replace

from leap.learn.config import TrainConfig
from leap.learn.policy import PolicyConfig


def tiny_config(log_dir, *, iterations: int = 4, **overrides) -> TrainConfig:
    """4 fake envs × rollout 4, 1 epoch of 2 minibatches, a 1-layer width-16 policy, ``iterations``
    iterations, a checkpoint every iteration, no validation."""
    cfg = TrainConfig(
        variant="active",
        device="cpu",
        num_envs=4,
        total_steps=iterations * 4 * 4,
        rollout=4,
        epochs=1,
        minibatches=2,
        policy=PolicyConfig(width=16, heads=2, layers=1, mlp_ratio=1),
        log_dir=str(log_dir),
        checkpoint_every=1,
        progress=False,
        validate_every=0,
    )
    return replace(cfg, **overrides)
