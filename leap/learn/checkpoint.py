"""Atomic training checkpoints and RNG-state capture (exact resume, docs/training.md).

A checkpoint is one ``torch.save`` file written to a temporary file in the same directory,
fsync'ed, then moved over ``path`` with ``os.replace`` (:func:`leap._io.atomic_output`; atomic on
POSIX and Windows): a run killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from leap._io import atomic_output

CHECKPOINT_VERSION = 1
"""Format version stored in every checkpoint; bumped on incompatible layout changes."""


class CheckpointError(ValueError):
    """A checkpoint or policy file that cannot be read, or cannot start or continue this run
    (missing, not a leap checkpoint, another variant, size or architecture). ``leap-train`` reports it
    in one line and exits with status 2."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (temp file + fsync + ``os.replace``).

    Args:
        path: Destination file; its directory is created if missing.
        state: Picklable dict (tensors, state dicts, plain Python).

    Returns:
        The destination path.
    """
    path = Path(path)
    with atomic_output(path) as tmp:
        torch.save({"version": CHECKPOINT_VERSION, **state}, tmp)
    return path


def load_checkpoint(path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointNotFoundError: ``path`` does not exist (a ``FileNotFoundError``).
        CheckpointError: the file is not a leap checkpoint of a supported version (a ``ValueError``).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(f"checkpoint {str(path)!r} does not exist")
    # weights_only=False: the file holds optimiser/RNG/curriculum state, and is our own output.
    state = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{str(path)!r} is not a leap training checkpoint of version {CHECKPOINT_VERSION}"
        )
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


# -- policy files (evaluation) --------------------------------------------------------------------
POLICY_KIND = "policy"
"""``state["kind"]`` of a policy file written by :func:`export_policy` (training checkpoints have none)."""

_POLICY_KEYS = (
    "iteration",
    "global_step",
    "pretrained_steps",
    "world_size",
    "num_envs",
    "rollout",
    "variant",
    "config",
    "train_config",
)


def export_policy(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Write the small evaluation file of a training checkpoint: what ``leap-eval`` needs.

    Keeps the policy weights, the variant, the training config (object and repr) and the training
    progress (iteration, environment steps); drops the optimiser, the environments' state and the
    RNG states (at the paper size those are hundreds of MB: every environment's belief maps). The
    file is a checkpoint of the same version with ``kind = "policy"``; ``leap-eval --checkpoint``
    reads it, ``leap-train --resume`` refuses it.

    Args:
        src: A checkpoint written by ``leap-train``.
        dst: Destination file (written atomically).

    Returns:
        The destination path.

    Raises:
        CheckpointNotFoundError: ``src`` does not exist (a ``FileNotFoundError``).
        CheckpointError: ``src`` is not a leap checkpoint or lacks the policy, variant or config (a
            ``ValueError``).
    """
    state = load_checkpoint(src)
    missing = [k for k in ("policy", "variant", "config") if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {str(src)!r} lacks {missing}: not a leap-train checkpoint")
    out = {k: state[k] for k in _POLICY_KEYS if k in state}
    out["policy"] = {k: v.detach().cpu().clone() for k, v in state["policy"].items()}
    out["kind"] = POLICY_KIND
    return save_checkpoint(dst, out)


def _main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m leap.learn.checkpoint",
        description="Export the policy file (weights + config, for leap-eval) of a leap-train checkpoint.",
    )
    p.add_argument("src", help="leap-train checkpoint (e.g. runs/leap/checkpoint.pt)")
    p.add_argument("dst", help="policy file to write (e.g. active.pt)")
    args = p.parse_args(argv)
    try:
        path = export_policy(args.src, args.dst)
    except CheckpointError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
