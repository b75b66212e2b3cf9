"""Process-wide heap setting for the long CPU episode loops of the evaluation CLIs.

An episode loop on the CPU allocates and frees tensors of many sizes every control step (depth
images, belief maps, the batch shrinking as episodes end). glibc's malloc serves blocks up to its
*dynamic* mmap threshold (which grows to 32 MB once large blocks are freed) from the heap, and a
heap fragmented by them is not given back: a paper-size evaluation of the four shipped policies on
a 2-core CPU machine grew to 19 GB resident (2026-12-19), while evaluating one policy again and again
does not grow. A fixed threshold of :data:`MMAP_THRESHOLD` serves the large blocks by ``mmap``, which
returns them to the OS on ``free``. Measured on the same machine (shared with other jobs): an Active
evaluation of 4 episodes at d = 1 ended at 429 MB instead of 535 MB, in 12.6 s against 10.6–11.1 s
without; a paper-set evaluation of 2 families peaked at 1.47 GB instead of 2.0 GB.

Only the CLIs call :func:`bound_heap_fragmentation` (library imports change no process state).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

MMAP_THRESHOLD = 1 << 20
"""Blocks of at least this many bytes are mmap'ed [bytes]."""
_M_MMAP_THRESHOLD = -3  # mallopt parameter number in glibc's malloc.h


def bound_heap_fragmentation() -> bool:
    """Fix glibc's mmap threshold at :data:`MMAP_THRESHOLD`; returns whether it was set (False off
    glibc, e.g. macOS, Windows or musl)."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        return bool(libc is not None and libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    except (OSError, AttributeError):
        return False
