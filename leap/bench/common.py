"""What every ``leap-bench`` case shares: the common options, input conversion and the Markdown table.

A case is a module of this package (:mod:`leap.bench.raycast`, :mod:`leap.bench.eikonal`, …) with

* ``CONFIG``: the frozen dataclass of its options, a subclass of :class:`Common` (tyro makes its fields
  the subcommand's flags);
* ``run(cfg, progress=None) -> list[dict]``: the measured rows (``progress`` a tqdm-like bar, advanced
  once per step that :func:`progress_total` counts);
* ``markdown(rows) -> str``: the table for people (the JSON keeps every field);
* optionally ``progress_total(cfg) -> int``: how many progress steps ``run`` takes (default: one per
  backend);
* optionally ``check(cfg, argv, prog) -> cfg``: its own up-front checks (after
  :func:`leap.bench.cli.check_invocation`'s).

:mod:`leap.bench.cli` maps subcommand names to these modules.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


def _default_device() -> str:
    try:
        import torch

        return "cuda:0" if torch.cuda.is_available() else "cpu"
    except Exception:
        return "cpu"


@dataclass(frozen=True, kw_only=True)
class Common:
    """Options shared by all sub-benchmarks."""

    device: str = field(default_factory=_default_device)
    """Torch device of the inputs ('cpu', 'cuda:0'); accelerated backends run where their inputs live."""
    backends: tuple[str, ...] = ("taichi", "warp")
    """Backends to measure (any registered name; 'numpy' only at small sizes)."""
    warmup: int = 3
    """Untimed calls before timing (compilation, caches)."""
    repeats: int = 10
    """Timed calls; the median and interquartile range are reported."""
    seed: int = 0
    """Seed of the random inputs."""
    json: Path | None = None
    """Write the results as JSON to this file (atomically)."""
    markdown: Path | None = None
    """Also write the Markdown table to this file."""


def progress_total(case, cfg: Common) -> int:
    """How many progress steps ``case.run(cfg)`` takes: the case's ``progress_total``, else one per backend."""
    own = getattr(case, "progress_total", None)
    return len(cfg.backends) if own is None else own(cfg)


class NoProgress:
    """A progress bar that shows nothing (``run(cfg)`` called without one)."""

    def set_description(self, _text: str) -> None:
        pass

    def update(self, _n: int = 1) -> None:
        pass


def torch_inputs(device: str, *arrays: np.ndarray):
    import torch

    return tuple(torch.from_numpy(np.ascontiguousarray(a)).to(device) for a in arrays)


def backend_inputs(backend, device: str, *arrays: np.ndarray):
    """Arrays in the kind the backend takes: torch on ``device`` if it accepts torch, else NumPy."""
    if backend.accepts_torch:
        return torch_inputs(device, *arrays)
    if not device.startswith("cpu"):
        raise ValueError(f"backend {backend.name!r} runs on NumPy (CPU) only; use --device cpu")
    return arrays


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table(rows: list[dict], keys: list[str], headers: list[str] | None = None) -> list[str]:
    """Markdown table lines of ``rows``' ``keys`` (missing values blank)."""
    headers = headers or keys
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
    return lines


def markdown(kind: str, rows: list[dict], body=None) -> str:
    """``### kind``, then ``body(rows)``'s lines (default: every key of every row, in first-seen order)."""
    if not rows:
        return f"### {kind}\n\n(no rows)\n"
    if body is None:
        keys = list(rows[0])
        for r in rows[1:]:
            keys += [k for k in r if k not in keys]
        lines = table(rows, keys)
    else:
        lines = body(rows)
    return "\n".join([f"### {kind}", "", *lines]) + "\n"


def check_cuda_graphs(cfg: Common) -> Common:
    """The ``check`` of the cases with a ``cuda_graphs`` option (env, train): refuse it (``CLIError``)
    off CUDA or with a backend that a CUDA graph cannot capture
    (:attr:`leap.api.Backend.cuda_graph_capturable`); ``cfg`` unchanged otherwise."""
    if cfg.cuda_graphs:
        from leap import cli_checks as cc

        cc.check_cuda_graphs(cfg.device, cfg.backends, flag="--backends")
    return cfg
