"""``leap-bench train``: end-to-end training steps/s of ``leap-train`` (rollout with the policy + PPO update)."""

from __future__ import annotations

import contextlib
import dataclasses
import gzip
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from leap.bench.common import Common, NoProgress, check_cuda_graphs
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
    cuda_graphs: bool = False
    """Replay each PPO minibatch step and each environment step's core as CUDA graphs (``leap-train
    --cuda-graphs``; CUDA and the warp backend)."""
    profile: Path | None = None
    """Also trace one more iteration after the timed ones with ``torch.profiler`` and write, in this
    directory, ``BACKEND-VARIANT.trace.json.gz`` (a Chrome trace) and ``BACKEND-VARIANT.profile.md``,
    its summary per phase (:mod:`leap.bench.profile`); the traced iteration is not timed."""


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
            iterations = cfg.warmup + cfg.repeats + (cfg.profile is not None)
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
                    cuda_graphs=cfg.cuda_graphs,
                    checkpoint_every=10**9,  # one checkpoint, at the end
                    stop_after=iterations,
                    log_dir=tmp,
                    progress=False,
                )
                stats: list[dict[str, float]] = []
                with _profiler(cfg, name, variant, skip=iterations - 1) as step:

                    def on_iteration(_i, st, out=stats, step=step):
                        out.append(st)
                        step()

                    train(tcfg, on_iteration=on_iteration)
            timed = stats[cfg.warmup : cfg.warmup + cfg.repeats]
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
                    "cuda_graphs": cfg.cuda_graphs,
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


@contextlib.contextmanager
def _profiler(cfg: TrainBench, backend: str, variant: str, *, skip: int):
    """Yields the callback that ends an iteration; with ``cfg.profile``, the iterations after the
    first ``skip`` are traced (the profiler's warm-up is the iteration before them) and the trace and
    its summary are written when the block ends."""
    if cfg.profile is None:
        yield lambda: None
        return
    import torch
    from torch.profiler import ProfilerActivity, profile, schedule

    from leap._io import atomic_output
    from leap.bench import profile as summary

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if torch.cuda.is_available() else [])
    cfg.profile.mkdir(parents=True, exist_ok=True)
    stem = cfg.profile / f"{backend}-{variant}"
    with profile(
        activities=activities, schedule=schedule(wait=max(skip - 1, 0), warmup=min(skip, 1), active=1)
    ) as prof:
        yield prof.step
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "trace.json"
        prof.export_chrome_trace(str(raw))
        events = summary.load_trace(raw)
        with atomic_output(stem.with_suffix(".trace.json.gz")) as out, gzip.open(out, "wb") as z:
            z.write(raw.read_bytes())
    with atomic_output(stem.with_suffix(".profile.md")) as out:
        out.write_text(summary.markdown(summary.summarize(events)))


def check(cfg: TrainBench, argv: list[str] | None, prog: str) -> TrainBench:
    """``--cuda-graphs`` needs a CUDA ``--device`` and backends whose kernels a graph captures."""
    return check_cuda_graphs(cfg)


def progress_total(cfg: TrainBench) -> int:
    return len(cfg.backends) * len(cfg.variants)


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("train", rows)


CONFIG = TrainBench
"""This case's options (the ``leap-bench train`` flags)."""
