"""Warp runtime glue: lazy initialisation, device selection, zero-copy wrapping, launches.

Nothing here runs at import time: :func:`ensure_init` calls ``wp.init()`` on first use (quietly),
and kernels compile on their first launch (Warp caches the binaries in its kernel cache).

The device follows the inputs (§1 "NumPy in, NumPy out"): NumPy arrays and CPU tensors run on
Warp's ``"cpu"`` device; a CUDA tensor runs on the same CUDA device, on torch's current stream,
so the launches compose with torch ops and CUDA-graph capture. Arrays are wrapped zero-copy
(``wp.array(copy=False)`` for NumPy, ``wp.from_torch`` for tensors); outputs are allocated by the
same library as the inputs, so a CUDA tensor in gives a CUDA tensor out with no host round trip.
Booleans travel as ``uint8`` views of the same memory.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import warp as wp

from leap._arrays import is_torch
from leap.api import BackendError

_LOCK = threading.Lock()
_READY = False

_NP_DTYPES = {
    wp.float32: np.float32,
    wp.float64: np.float64,
    wp.int32: np.int32,
    wp.int64: np.int64,
    wp.uint8: np.uint8,
}


def ensure_init() -> None:
    """Initialise Warp once, without the start-up banner."""
    global _READY
    if _READY:
        return
    with _LOCK:
        if not _READY:
            wp.config.quiet = True  # Warp < 1.10
            if hasattr(wp, "LOG_WARNING"):
                wp.config.log_level = wp.LOG_WARNING  # Warp ≥ 1.10 (replaces `quiet`)
            wp.init()
            _READY = True


def device_of(x: Any) -> wp.context.Device:
    """The Warp device for an input: ``"cpu"`` for NumPy and CPU tensors, else the tensor's CUDA device.

    Raises:
        BackendError: a CUDA tensor was given but Warp sees no CUDA device (no driver, or a
            CPU-only Warp build), naming the device that was asked for.
    """
    ensure_init()
    if is_torch(x) and x.device.type != "cpu":
        if x.device.type != "cuda":
            raise BackendError(f"the 'warp' backend runs on CPU or CUDA; got a tensor on {x.device}")
        if not wp.is_cuda_available():
            raise BackendError(
                f"a tensor on {x.device} asks for CUDA, but Warp found no CUDA device (is the NVIDIA "
                "driver installed and visible to this process?); pass CPU tensors or NumPy arrays to "
                "run on Warp's CPU device"
            )
        return wp.device_from_torch(x.device)
    return wp.get_device("cpu")


@contextlib.contextmanager
def stream_scope(x: Any) -> Iterator[None]:
    """Launch on torch's current CUDA stream for CUDA tensors; a no-op on the CPU.

    Everything leap launches on a device goes through this scope, so its work is ordered with
    torch's by that one stream, and no cross-stream event is recorded (``sync_enter=False``): an
    event wait on Warp's own (uncaptured) stream would invalidate a CUDA graph capture on torch's
    stream (CUDA error 905, seen on an H100). Work a caller launched on another Warp stream that
    produced our inputs must be synchronised by the caller, as with any torch stream.
    """
    if is_torch(x) and x.device.type == "cuda":
        with wp.ScopedStream(wp.stream_from_torch(x.device), sync_enter=False):
            yield
    else:
        yield


def wrap(x: Any, dtype: Any, device: Any) -> wp.array:
    """Zero-copy Warp view of a NumPy array or torch tensor (bool → uint8 view of the same bytes).

    Non-contiguous inputs are wrapped with their strides (Warp indexes strided arrays).
    """
    if is_torch(x):
        import torch

        if x.dtype == torch.bool:
            x = x.view(torch.uint8)
        return wp.from_torch(x.detach(), dtype=dtype, requires_grad=False)
    a = np.asarray(x)
    if a.dtype == np.bool_:
        a = a.view(np.uint8)
    return wp.array(a, dtype=dtype, device=device, copy=False)


def empty_like_kind(like: Any, shape: Sequence[int], np_dtype: Any) -> Any:
    """An uninitialised NumPy array, or a tensor on ``like``'s device, of ``shape`` and dtype."""
    if is_torch(like):
        import torch

        return torch.empty(tuple(shape), dtype=getattr(torch, np.dtype(np_dtype).name), device=like.device)
    return np.empty(tuple(shape), dtype=np_dtype)


def launch(kernel: Any, dim: int | Sequence[int], inputs: Sequence[Any], device: Any) -> None:
    """``wp.launch`` that skips empty grids (zero environments, zero rays)."""
    dims = (dim,) if isinstance(dim, int) else tuple(dim)
    if min(dims, default=0) <= 0:
        return
    wp.launch(kernel, dim=dims, inputs=list(inputs), device=device)


def to_host(a: wp.array) -> np.ndarray:
    """Copy a (small) Warp array to a NumPy array on the host (synchronises the device)."""
    return a.numpy()
