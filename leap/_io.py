"""Atomic file output: every file leap writes (checkpoints, caches, tables, JSON, figures) appears
whole or not at all.

:func:`atomic_output` hands out a temporary path in the destination's directory; when the ``with``
block ends normally the file is fsync'ed, given the permissions a plain ``open`` would have given it
(``0o666`` less the umask: ``tempfile.mkstemp`` creates ``0o600``) and moved over the destination with
``os.replace`` (atomic on POSIX and Windows). On an exception the temporary file is removed and the
destination is left as it was.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_output", "remove_stale_temps", "truncate_jsonl", "write_text_atomic"]


def _default_mode() -> int:
    """``0o666`` less the process umask (what ``open(path, "w")`` gives a new file)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_output(path: str | os.PathLike, *, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; it replaces ``path`` on success.

    Args:
        path: Destination; its directory is created if missing.
        suffix: Suffix of the temporary name (e.g. ``.tmp.png``, for writers that pick the format from
            the extension).

    Yields:
        The temporary file's path (an existing empty file).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def temp_pattern(name: str, *, suffix: str = ".tmp") -> str:
    """The glob pattern of :func:`atomic_output`'s temporary files for a destination called ``name``
    (``.<name>.<random>.tmp``)."""
    return f".{name}.*{suffix}"


def remove_stale_temps(directory: str | os.PathLike, names: tuple[str, ...] | list[str]) -> list[Path]:
    """Remove the temporary files :func:`atomic_output` left in ``directory`` for the destinations
    ``names`` when its process was killed mid-write (no ``finally`` ran); returns the paths removed.

    Call it when a run starts or resumes in ``directory``, before it writes: a temporary file of a
    write in flight in another process would go too (two runs writing one directory is an error anyway).
    A missing directory is left missing.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for name in names:
        for tmp in sorted(directory.glob(temp_pattern(name))):
            if tmp.is_file() and not tmp.is_symlink():
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def truncate_jsonl(path: str | os.PathLike, key: str, last: int | float) -> int:
    """Drop the records of a JSON-lines log whose ``key`` exceeds ``last``; returns how many it dropped.

    A run killed between two checkpoints has logged iterations that its resume repeats; the resume
    calls this with the checkpoint's iteration (or step) so the log holds each one once. The file is
    rewritten atomically, and only when something is dropped; a missing file is left missing.

    A kill in the middle of an append leaves a torn last line (not JSON): it is dropped too, with a
    warning on stderr (it counts among the dropped records). Any other line that is not a JSON object
    with a numeric ``key`` — a torn line in the middle, or a complete last line without the key —
    raises ``ValueError`` naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        return 0
    lines = path.read_bytes().splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    kept, dropped = [], 0
    for n, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        line = raw.decode("utf-8", errors="replace")
        try:
            value = json.loads(raw.decode("utf-8"))[key]
            float(value)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            if n == len(lines):  # the append a kill cut off
                print(
                    f"warning: {str(path)!r} line {n}: dropped a torn last line (a write cut off, "
                    f"e.g. by a kill): {line[:80]!r}",
                    file=sys.stderr,
                )
                dropped += 1
                continue
            raise ValueError(f"{str(path)!r} line {n}: expected a JSON object with a numeric {key!r}") from e
        except (ValueError, KeyError, TypeError, IndexError) as e:
            raise ValueError(f"{str(path)!r} line {n}: expected a JSON object with a numeric {key!r}") from e
        if value > last:
            dropped += 1
        else:
            kept.append(line + "\n")
    if dropped:
        write_text_atomic(path, "".join(kept))
    return dropped
