"""Taichi runtime: lazy ``ti.init``, arch selection from the inputs, and array plumbing.

Taichi has one global arch per process. Nothing here runs at import time: the first operation
calls :func:`ensure_arch` with the arch its inputs need, and Taichi is initialised then
(``log_level=ti.WARN``, no fallback). The rules (see ``docs/backend-taichi.md``):

* NumPy arrays and CPU torch tensors need ``ti.cpu``; CUDA torch tensors need ``ti.cuda``.
* ``LEAP_TAICHI_ARCH`` (``cpu`` or ``cuda``) forces the arch at initialisation.
* Once initialised on CUDA, NumPy / CPU-torch inputs are still accepted (Taichi copies them to
  the device and back around each launch: correct, but slower). Once initialised on CPU, a CUDA
  tensor is refused with a :class:`~leap.api.BackendError`: re-initialising would invalidate
  every Taichi object another caller may hold, so we never do it behind the caller's back.
* Asking for CUDA on a machine without it raises a :class:`~leap.api.BackendError` saying so
  (Taichi's silent CPU fallback is disabled).

Arrays go to kernels as ``ti.types.ndarray()`` arguments: NumPy arrays and torch tensors are
passed by pointer (zero-copy), so a CUDA tensor in gives a CUDA tensor out with no host trip.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import io
import os
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numpy as np

from leap._arrays import is_torch
from leap.api import BackendError

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # no banner on import

import taichi as ti

ARCH_ENV = "LEAP_TAICHI_ARCH"
"""Environment variable that forces the Taichi arch ('cpu' or 'cuda')."""

_ARCHS = {"cpu": ti.cpu, "cuda": ti.cuda}
_lock = threading.Lock()
_current: str | None = None
_cuda_index: int | None = None


# -- the thread's floating-point environment -------------------------------------------------------
# Taichi's CPU runtime switches the calling thread to flush-to-zero / denormals-are-zero (x86 MXCSR)
# in ti.init and again at every kernel launch, and leaves it so. Afterwards NumPy, torch and Warp in
# that thread flush denormals too (measured: 1e-39 * 1 == 0 after ti.init), so any other code's
# results would depend on whether a Taichi call ran before (found as a belief map that changed in
# its last bits when a Taichi test had run earlier in the process). Every Taichi entry point of
# this backend therefore restores the caller's environment (C99 fegetenv / fesetenv) on return.
# Taichi's own results are unchanged: its kernels still run under its settings.
_F = TypeVar("_F", bound=Callable[..., Any])


def _load_libm() -> Any:
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
        lib.fegetenv.argtypes = lib.fesetenv.argtypes = [ctypes.c_void_p]
        return lib
    except (OSError, AttributeError):  # no C math library with fenv (exotic platforms): no guard
        return None


_LIBM = _load_libm()
_FENV_BYTES = 512
"""Room for a C ``fenv_t`` (32 bytes on x86-64 glibc, 8 on aarch64): generous on purpose."""


@contextlib.contextmanager
def preserve_fp_env() -> Iterator[None]:
    """Run the body, then restore this thread's floating-point environment (rounding mode,
    exception flags, flush-to-zero / denormals-are-zero) to what it was on entry."""
    if _LIBM is None:
        yield
        return
    saved = ctypes.create_string_buffer(_FENV_BYTES)
    if _LIBM.fegetenv(saved) != 0:
        yield
        return
    try:
        yield
    finally:
        _LIBM.fesetenv(saved)


def keeps_fp_env(fn: _F) -> _F:
    """Decorator form of :func:`preserve_fp_env` for the backend's entry points."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with preserve_fp_env():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def current_arch() -> str | None:
    """The arch Taichi was initialised with by this module ('cpu', 'cuda'), or ``None`` before."""
    return _current


def required_arch(*arrays: Any) -> str:
    """'cuda' if any argument is a CUDA torch tensor, else 'cpu'."""
    for a in arrays:
        if is_torch(a) and a.device.type == "cuda":
            return "cuda"
        if is_torch(a) and a.device.type != "cpu":
            raise BackendError(f"the taichi backend runs on CPU or CUDA tensors, got a tensor on {a.device}")
    return "cpu"


def _cuda_device(*arrays: Any) -> int | None:
    for a in arrays:
        if is_torch(a) and a.device.type == "cuda":
            return a.device.index if a.device.index is not None else 0
    return None


@keeps_fp_env
def ensure_arch(*arrays: Any) -> str:
    """Initialise Taichi on first use with the arch ``arrays`` need; check it on later calls.

    Args:
        arrays: The NumPy arrays / torch tensors of one operation.

    Returns:
        The arch in use ('cpu' or 'cuda').

    Raises:
        BackendError: ``LEAP_TAICHI_ARCH`` is invalid or conflicts with the inputs, CUDA was
            asked for and is not available, or Taichi already runs on CPU and CUDA tensors
            arrive (one arch per process).
    """
    global _current, _cuda_index
    need = required_arch(*arrays)
    with _lock:
        if _current is None:
            forced = os.environ.get(ARCH_ENV, "").strip().lower()
            if forced and forced not in _ARCHS:
                raise BackendError(f"{ARCH_ENV} must be one of {sorted(_ARCHS)}, got {forced!r}")
            arch = forced or need
            if arch == "cpu" and need == "cuda":
                raise BackendError(
                    f"{ARCH_ENV}=cpu forces Taichi onto the CPU, but the inputs are CUDA tensors; "
                    f"pass CPU tensors / NumPy arrays or unset {ARCH_ENV}"
                )
            try:
                # ti.init prints "[Taichi] Starting on arch=…" unconditionally: keep it quiet.
                with contextlib.redirect_stdout(io.StringIO()):
                    ti.init(
                        arch=_ARCHS[arch],
                        log_level=ti.WARN,
                        enable_fallback=False,
                        fast_math=False,
                        offline_cache=True,
                    )
            except Exception as e:  # Taichi raises RuntimeError-like errors without CUDA
                if arch == "cuda":
                    raise BackendError(
                        "Taichi could not initialise on CUDA (asked for by "
                        + (f"{ARCH_ENV}=cuda" if forced else "CUDA tensor inputs")
                        + f"): no usable CUDA device or driver ({type(e).__name__}: {e})"
                    ) from e
                raise BackendError(f"Taichi failed to initialise on {arch}: {e}") from e
            _current = arch
        if need == "cuda":
            if _current != "cuda":
                raise BackendError(
                    "Taichi is already initialised on cpu in this process (one arch per process) and "
                    "cannot take CUDA tensors; start a new process, or set LEAP_TAICHI_ARCH=cuda, or "
                    "make the first taichi call with CUDA tensors"
                )
            dev = _cuda_device(*arrays)
            if _cuda_index is None:
                _cuda_index = dev
            elif dev != _cuda_index:
                raise BackendError(
                    f"Taichi runs on cuda:{_cuda_index} in this process; got tensors on cuda:{dev}"
                )
        return _current


# ------------------------------------------------------------------------------------------------
# Array plumbing (NumPy or torch, same kind and device as a reference array)
# ------------------------------------------------------------------------------------------------
_NP_DTYPES = {
    "float32": np.float32,
    "float64": np.float64,
    "int32": np.int32,
    "int16": np.int16,
    "int64": np.int64,
    "uint8": np.uint8,
    "bool": np.bool_,
}


def empty(like: Any, shape: tuple[int, ...], dtype: str) -> Any:
    """An uninitialised array of ``shape``/``dtype`` of the same kind and device as ``like``."""
    if is_torch(like):
        import torch

        return torch.empty(shape, dtype=getattr(torch, dtype), device=like.device)
    return np.empty(shape, _NP_DTYPES[dtype])


def full(like: Any, shape: tuple[int, ...], dtype: str, value: float) -> Any:
    """Like :func:`empty`, filled with ``value``."""
    out = empty(like, shape, dtype)
    out.fill_(value) if is_torch(out) else out.fill(value)
    return out


def from_numpy(like: Any, a: np.ndarray) -> Any:
    """``a`` as the same kind/device as ``like`` (host → device copy for CUDA tensors)."""
    if is_torch(like):
        import torch

        return torch.from_numpy(np.ascontiguousarray(a)).to(like.device)
    return np.ascontiguousarray(a)


def contiguous(x: Any) -> Any:
    """A C-contiguous version of ``x`` (``x`` itself when it already is)."""
    if is_torch(x):
        return x.contiguous()
    return np.ascontiguousarray(x)


def is_contiguous(x: Any) -> bool:
    return bool(x.is_contiguous()) if is_torch(x) else bool(x.flags.c_contiguous)


def as_u8(x: Any) -> Any:
    """A bool array viewed as uint8 (same memory), for kernels (Taichi ndarrays take no bool)."""
    x = contiguous(x)
    if is_torch(x):
        import torch

        return x.view(torch.uint8)
    return x.view(np.uint8)


def as_int32(x: Any) -> Any:
    """An integer array as contiguous int32 (``x`` itself when it already is)."""
    if is_torch(x):
        import torch

        return x.to(torch.int32).contiguous()
    return np.ascontiguousarray(x, np.int32)


def to_host(x: Any) -> np.ndarray:
    """A NumPy copy/view of ``x`` on the host."""
    if is_torch(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def copy_into(dst: Any, src: Any) -> None:
    """``dst[...] = src`` for two arrays of the same kind."""
    if is_torch(dst):
        dst.copy_(src)
    else:
        dst[...] = src


def sync() -> None:
    """Wait for launched kernels (a no-op before initialisation)."""
    if _current is not None:
        ti.sync()
