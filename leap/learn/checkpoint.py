"""Atomic, checksummed training checkpoints and RNG-state capture (exact resume, docs/training.md).

A checkpoint (and a policy file, of leap-train or leap-go2) is written to a temporary file in the same
directory, fsync'ed, then moved over ``path`` with ``os.replace`` (:func:`leap._io.atomic_output`;
atomic on POSIX and Windows): a run killed mid-write leaves the previous checkpoint intact, and the
next run removes the orphaned temporary file (:func:`leap._io.remove_stale_temps`).

File layout (:func:`write_file`): a 64-byte header, then the ``torch.save`` archive of the content::

    offset  size  field
         0    12  magic  b"\\x89LEAP-TORCH\\n"
        12     4  format version (little-endian uint32, FILE_FORMAT)
        16     8  payload length in bytes (little-endian uint64)
        24    32  SHA-256 digest of the payload
        56     8  zero padding
        64     …  payload: the torch.save (zip) archive

:func:`read_file` checks the length (a truncated file) and the digest (any flipped bit, inside a
tensor or not) before unpickling anything. Files written before the header existed (a bare
``torch.save`` archive, e.g. the policies shipped under ``leap/data/policies`` and
``leap/go2/data/pi_loco.pt``) are read without verification. Every way a file can fail to read —
missing, empty, truncated, corrupt, text, foreign — raises :class:`CheckpointError`, one line.
"""

from __future__ import annotations

import hashlib
import io
import os
import random
import struct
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
    (missing, unreadable, empty, truncated, failing its checksum, not a leap checkpoint, another
    variant, size or architecture). Every command that loads one (``leap-train``, ``leap-eval``,
    ``leap-go2``, ``python -m leap.learn.checkpoint``) reports it in one line and exits with status 2."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


FILE_MAGIC = b"\x89LEAP-TORCH\n"
"""First 12 bytes of a file written by :func:`write_file` (a checksummed leap file)."""
FILE_FORMAT = 1
"""Version of the header layout (module docstring), not of the content (:data:`CHECKPOINT_VERSION`)."""
_HEADER = struct.Struct("<12sIQ32s8x")
HEADER_SIZE = _HEADER.size
"""Bytes before the payload (64)."""
_LEGACY_PREFIXES = (b"PK\x03\x04", b"\x80")
"""How a bare ``torch.save`` file starts: a zip archive (torch ≥ 1.6) or a pickle (the legacy format)."""
_CHUNK = 1 << 20


def error_line(e: BaseException, limit: int = 200) -> str:
    """``Type: message`` of an exception on one line (torch's messages span several)."""
    text = " ".join(str(e).split())
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _digest(f, start: int, length: int) -> bytes:
    """SHA-256 of ``length`` bytes of the open binary file ``f`` from ``start``."""
    h = hashlib.sha256()
    f.seek(start)
    left = length
    while left > 0:
        chunk = f.read(min(_CHUNK, left))
        if not chunk:
            break
        h.update(chunk)
        left -= len(chunk)
    return h.digest()


class _Window(io.RawIOBase):
    """A read-only view of bytes ``[start, start + length)`` of an open file, as its own file from 0
    (``torch.load`` reads the payload in place, without copying it into memory first)."""

    def __init__(self, f, start: int, length: int) -> None:
        super().__init__()
        self._f, self._start, self._len, self._pos = f, start, length, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._len}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def readinto(self, b) -> int:
        n = max(0, min(len(b), self._len - self._pos))
        if n == 0:
            return 0
        self._f.seek(self._start + self._pos)
        got = self._f.readinto(memoryview(b)[:n])
        self._pos += got
        return got


def write_file(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` with ``torch.save`` behind a checksummed header (module docstring), atomically.

    Args:
        path: Destination file; its directory is created if missing.
        obj: Anything ``torch.save`` takes.

    Returns:
        The destination path.
    """
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w+b") as f:
        f.write(bytes(HEADER_SIZE))
        torch.save(obj, f)
        f.flush()
        length = f.tell() - HEADER_SIZE
        digest = _digest(f, HEADER_SIZE, length)
        f.seek(0)
        f.write(_HEADER.pack(FILE_MAGIC, FILE_FORMAT, length, digest))
    return path


def read_file(
    path: str | os.PathLike, *, map_location: str | torch.device = "cpu", what: str = "checkpoint"
) -> Any:
    """Read a file written by :func:`write_file` (its length and SHA-256 verified first), or a bare
    ``torch.save`` file of an older version (read unverified).

    Args:
        path: The file.
        map_location: ``torch.load``'s.
        what: What the file should be, for the messages ("checkpoint", "policy file").

    Raises:
        CheckpointNotFoundError: ``path`` does not exist (a ``FileNotFoundError``).
        CheckpointError: anything else that keeps the file from being read: not a regular file,
            unreadable, empty, truncated, a checksum mismatch, not a torch file (text, other formats),
            or a torch file that fails to unpickle. One line, naming the file.
    """
    path = Path(path)
    name = repr(str(path))
    if not path.exists():
        raise CheckpointNotFoundError(f"{what} {name} does not exist")
    if not path.is_file():
        raise CheckpointError(f"{what} {name} is not a regular file")
    try:
        f = open(path, "rb")
    except OSError as e:
        raise CheckpointError(f"cannot open {what} {name}: {error_line(e)}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(HEADER_SIZE)
        if not head:
            raise CheckpointError(f"{what} {name} is empty (0 bytes): not a {what}; a write cut off?")
        if head.startswith(FILE_MAGIC):
            if len(head) < HEADER_SIZE:
                raise CheckpointError(f"{what} {name} is truncated: {size} bytes, shorter than its header")
            _, fmt, length, digest = _HEADER.unpack(head)
            if fmt != FILE_FORMAT:
                raise CheckpointError(
                    f"{what} {name} has header format {fmt}; this leap reads format {FILE_FORMAT} "
                    "(a newer leap wrote it, or the header is corrupt)"
                )
            if size != HEADER_SIZE + length:
                state = "truncated" if size < HEADER_SIZE + length else "corrupt (longer than written)"
                raise CheckpointError(
                    f"{what} {name} is {state}: {size - HEADER_SIZE} payload bytes, its header says {length}"
                )
            if _digest(f, HEADER_SIZE, length) != digest:
                raise CheckpointError(
                    f"{what} {name} is corrupt: its content does not match the SHA-256 checksum "
                    "written with it (a damaged or modified file)"
                )
            source = io.BufferedReader(_Window(f, HEADER_SIZE, length), _CHUNK)
        elif head.startswith(_LEGACY_PREFIXES):  # written before the header existed: unverified
            f.seek(0)
            source = f
        else:
            raise CheckpointError(
                f"{what} {name} is not a leap {what} (neither a checksummed leap file nor a torch.save "
                "archive: text, another format, or a corrupt header)"
            )
        try:
            # weights_only=False: the files hold optimiser/RNG/curriculum state, and are our own output.
            return torch.load(source, map_location=map_location, weights_only=False)
        except Exception as e:  # (unpickling a damaged or foreign file can raise anything)
            raise CheckpointError(
                f"{what} {name} cannot be read (truncated, corrupt, or not a leap {what}): {error_line(e)}"
            ) from None


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically and checksummed (:func:`write_file`).

    Args:
        path: Destination file; its directory is created if missing.
        state: Picklable dict (tensors, state dicts, plain Python).

    Returns:
        The destination path.
    """
    return write_file(path, {"version": CHECKPOINT_VERSION, **state})


def load_checkpoint(path: str | os.PathLike, *, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (:func:`read_file`: verified when it has
    a checksum).

    Raises:
        CheckpointNotFoundError: ``path`` does not exist (a ``FileNotFoundError``).
        CheckpointError: the file cannot be read, or is not a leap checkpoint of a supported version
            (a ``ValueError``).
    """
    state = read_file(path, map_location=map_location)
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
