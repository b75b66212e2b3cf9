"""Atomic training checkpoints and RNG-state capture (exact resume, docs/training.md).

A checkpoint is one ``torch.save`` file written to ``<path>.tmp.<pid>`` in the same directory,
flushed and fsync'ed, then moved over ``path`` with ``os.replace`` (atomic on POSIX and Windows):
a run killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_VERSION = 1
"""Format version stored in every checkpoint; bumped on incompatible layout changes."""


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (temp file + fsync + ``os.replace``).

    Args:
        path: Destination file; its directory is created if missing.
        state: Picklable dict (tensors, state dicts, plain Python).

    Returns:
        The destination path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp.{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save({"version": CHECKPOINT_VERSION, **state}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_checkpoint(path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: the file is not a leap checkpoint of a supported version.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"resume checkpoint {str(path)!r} does not exist")
    # weights_only=False: the file holds optimiser/RNG/curriculum state, and is our own output.
    state = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{str(path)!r} is not a leap training checkpoint of version {CHECKPOINT_VERSION}")
    return state


def rng_state(generators: dict[str, torch.Generator]) -> dict[str, Any]:
    """Snapshot every RNG that training draws from: Python, NumPy, torch (CPU + CUDA) and the
    named explicit generators."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 (the legacy global RNG, in case a dependency draws from it)
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "generators": {k: g.get_state() for k, g in generators.items()},
    }


def set_rng_state(state: dict[str, Any], generators: dict[str, torch.Generator]) -> None:
    """Restore :func:`rng_state` (explicit generators are matched by name)."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    missing = set(generators) - set(state["generators"])
    if missing:
        raise ValueError(f"checkpoint lacks RNG state for generators {sorted(missing)}")
    for k, g in generators.items():
        g.set_state(state["generators"][k])
