"""``leap-bench train``: end-to-end training steps/s of ``leap-train`` (rollout with the policy + PPO update)."""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from typing import Literal

import numpy as np

from leap.bench.common import Common, NoProgress
from leap.bench.common import markdown as _markdown


@dataclass(frozen=True, kw_only=True)
class TrainBench(Common):
    """End-to-end training steps/s: ``leap-train`` iterations (rollout + PPO update), per backend."""

    preset: Literal["paper", "cpu"] = "paper"
    """``leap-train`` preset whose network, image, rollout, minibatches and bf16 are timed."""
    variants: tuple[str, ...] = ("active",)
    """Variants (§11; the gaze-less passive/sweep policies have fewer outputs, the same network)."""
    envs: int = 4096
    """Environments (replaces the preset's)."""
    tile_seeds: int = 1
    """Training tiles per family in the pool (the first seeds of the preset's; the pool's size costs
    memory, not time)."""
    compile: bool = False
    """torch.compile the policy forward (``leap-train --compile``); the warm-up iterations compile."""


def run(cfg: TrainBench, progress=None) -> list[dict]:
    """``warmup + repeats`` iterations of :func:`leap.learn.train.train` per (backend, variant) in a
    scratch log directory; per-iteration wall times from ``train``'s own clock (both phases end in a
    host read-back, so the device work is included); the median and IQR of the timed iterations."""
    progress = NoProgress() if progress is None else progress
    import torch

    from leap.learn.config import preset
    from leap.learn.train import train

    if cfg.envs < 1:
        raise ValueError(f"envs must be ≥ 1, got {cfg.envs}")
    if cfg.tile_seeds < 1:
        raise ValueError(f"tile_seeds must be ≥ 1, got {cfg.tile_seeds}")
    if cfg.repeats < 1 or cfg.warmup < 0:
        raise ValueError(f"repeats must be ≥ 1 and warmup ≥ 0, got {cfg.repeats} and {cfg.warmup}")
    rows = []
    for name in cfg.backends:
        for variant in cfg.variants:
            progress.set_description(f"train {name} {variant}")
            base = preset(cfg.preset, variant)
            iterations = cfg.warmup + cfg.repeats
            samples = base.rollout * cfg.envs
            with tempfile.TemporaryDirectory(prefix="leap-bench-train-") as tmp:
                tcfg = dataclasses.replace(
                    base,
                    backend=name,
                    device=cfg.device,
                    num_envs=cfg.envs,
                    env=dataclasses.replace(base.env, num_envs=cfg.envs),
                    total_steps=iterations * samples,
                    minibatches=min(base.minibatches, samples),
                    tile_seeds=base.tile_seeds[: cfg.tile_seeds],
                    seed=cfg.seed,
                    bf16=base.bf16 and not cfg.device.startswith("cpu"),
                    compile=cfg.compile,
                    checkpoint_every=10**9,  # one checkpoint, at the end
                    stop_after=iterations,
                    log_dir=tmp,
                    progress=False,
                )
                stats: list[dict[str, float]] = []
                train(tcfg, on_iteration=lambda _i, st, out=stats: out.append(st))
            timed = stats[cfg.warmup :]
            it_s = np.array([samples / st["steps_per_s"] for st in timed])
            q25, q50, q75 = np.percentile(it_s, [25, 50, 75])
            rows.append(
                {
                    "backend": name,
                    "variant": variant,
                    "preset": cfg.preset,
                    "envs": cfg.envs,
                    "rollout": base.rollout,
                    "bf16": tcfg.bf16,
                    "compile": cfg.compile,
                    "s_per_iteration": float(q50),
                    "s_per_iteration_iqr": float(q75 - q25),
                    "rollout_s": float(np.median([st["rollout_s"] for st in timed])),
                    "update_s": float(np.median([st["update_s"] for st in timed])),
                    "train_steps_per_s": float(samples / q50),
                    "torch_threads": torch.get_num_threads(),
                }
            )
            progress.update(1)
    return rows


def progress_total(cfg: TrainBench) -> int:
    return len(cfg.backends) * len(cfg.variants)


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("train", rows)


CONFIG = TrainBench
"""This case's options (the ``leap-bench train`` flags)."""
