"""The comparison harness: one seed per session, device plumbing, and the one compare function.

Every conformance test computes with the candidate backend and the NumPy reference on the same
inputs, then calls :func:`assert_matches` with the ``(op, output)`` whose entry in
:mod:`conformance.tolerances` says how close they must be. Failure messages carry the session seed
so a failure can be replayed with ``LEAP_CONFORMANCE_SEED``.
"""

from __future__ import annotations

import math
import os
import secrets
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np

from conformance.tolerances import tolerance
from leap._arrays import is_torch

SEED_ENV = "LEAP_CONFORMANCE_SEED"
"""Environment variable that fixes the session seed (to replay a failure)."""
BACKENDS_ENV = "LEAP_CONFORMANCE_BACKENDS"
"""Environment variable narrowing the backends under test (comma-separated names)."""
REFERENCE = "numpy"
"""The backend every other backend is compared to."""
DEVICES = ("numpy", "torch-cpu", "cuda")
"""Input kinds: NumPy arrays; CPU torch tensors; CUDA torch tensors (``accepts_torch`` backends)."""


def _session_seed() -> int:
    text = os.environ.get(SEED_ENV, "").strip()
    if not text:
        return secrets.randbits(32)
    try:
        return int(text, 0)
    except ValueError:
        raise ValueError(f"{SEED_ENV} must be an integer, got {text!r}") from None


SEED: int = _session_seed()
"""This session's seed: fresh random inputs every run unless ``LEAP_CONFORMANCE_SEED`` is set."""


def replay_hint() -> str:
    return f"conformance seed {SEED} (replay: {SEED_ENV}={SEED})"


def rng_for(*key: object) -> np.random.Generator:
    """A generator determined by the session seed and ``key`` (e.g. the test's name and case).

    Tests key their inputs by their own name, not by backend or device, so every backend sees the
    same inputs in a session and the reference result can be computed once (:func:`cached`).
    """
    return np.random.default_rng([SEED, zlib.crc32(repr(key).encode())])


_CACHE: dict[tuple, Any] = {}


def cached(key: tuple, compute: Callable[[], Any]) -> Any:
    """``compute()`` once per session and key (reference results shared by all backends)."""
    if key not in _CACHE:
        _CACHE[key] = compute()
    return _CACHE[key]


# ------------------------------------------------------------------------------------------------
# Devices
# ------------------------------------------------------------------------------------------------
def cuda_available() -> bool:
    try:
        import torch
    except ImportError:
        return False
    return bool(torch.cuda.is_available())


def to_device(x: np.ndarray, device: str) -> Any:
    """The NumPy array ``x`` as the input kind ``device`` ('numpy', 'torch-cpu', 'cuda')."""
    if device == "numpy":
        return np.array(x, copy=True)
    import torch

    t = torch.from_numpy(np.array(x, copy=True))
    return t.cuda() if device == "cuda" else t


def to_numpy(x: Any) -> np.ndarray:
    """A host NumPy copy of an array or tensor."""
    if is_torch(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def check_kind(name: str, x: Any, device: str, *, dtype: str, shape: tuple[int, ...]) -> None:
    """Assert an output is of the input kind (NumPy, or a torch tensor on the same device), dtype and shape."""
    if device == "numpy":
        assert isinstance(x, np.ndarray), (
            f"{name}: NumPy inputs must give a numpy.ndarray, got {type(x).__name__}"
        )
        got_dtype = x.dtype.name
    else:
        assert is_torch(x), f"{name}: torch inputs must give a torch.Tensor, got {type(x).__name__}"
        want = "cuda" if device == "cuda" else "cpu"
        assert x.device.type == want, f"{name}: expected a tensor on {want}, got one on {x.device}"
        got_dtype = str(x.dtype).removeprefix("torch.")
    assert got_dtype == dtype, f"{name}: expected dtype {dtype}, got {got_dtype}"
    assert tuple(x.shape) == tuple(shape), f"{name}: expected shape {tuple(shape)}, got {tuple(x.shape)}"


# ------------------------------------------------------------------------------------------------
# Comparison
# ------------------------------------------------------------------------------------------------
def mismatches(op: str, output: str, candidate: Any, reference: Any) -> np.ndarray:
    """Elementwise: where the candidate does NOT match the reference under the table entry.

    Match means |c − r| ≤ atol + rtol·|r| for finite r, c == r for infinite r; NaN never matches.
    Booleans and integers match when equal (unless the entry has a tolerance).
    """
    tol = tolerance(op, output)
    c, r = to_numpy(candidate), to_numpy(reference)
    if c.shape != r.shape:
        raise AssertionError(f"{op}/{output}: candidate shape {c.shape} != reference shape {r.shape}")
    if c.dtype == bool or r.dtype == bool:
        return c != r
    c64, r64 = c.astype(np.float64), r.astype(np.float64)
    with np.errstate(invalid="ignore"):
        close = np.abs(c64 - r64) <= tol.atol + tol.rtol * np.abs(r64)
    same_inf = np.isinf(r64) & (c64 == r64)
    return ~(np.where(np.isfinite(r64), close, same_inf) & ~np.isnan(c64))


def assert_matches(
    op: str,
    output: str,
    candidate: Any,
    reference: Any,
    *,
    ambiguous: np.ndarray | None = None,
    context: str = "",
) -> None:
    """Fail unless ``candidate`` matches ``reference`` per the ``(op, output)`` tolerance entry.

    Args:
        op: Operation name (a key of the tolerance table).
        output: Output name (a key of the tolerance table).
        candidate: The backend's output (array or tensor).
        reference: The reference output, same shape.
        ambiguous: Elements the test proved ambiguous from the inputs/reference (same shape,
            bool): they may differ, but at most ``floor(max_fraction · size)`` of them.
        context: Words added to the failure message (the case, the step, ...).
    """
    tol = tolerance(op, output)
    bad = mismatches(op, output, candidate, reference)
    amb = np.zeros_like(bad) if ambiguous is None else np.broadcast_to(np.asarray(ambiguous, bool), bad.shape)
    excused = bad & amb
    unexplained = bad & ~amb
    cap = math.floor(tol.max_fraction * bad.size)
    if not unexplained.any() and excused.sum() <= cap:
        return
    c, r = to_numpy(candidate), to_numpy(reference)
    worst = np.argwhere(unexplained if unexplained.any() else excused)[:6]
    examples = "; ".join(
        f"{tuple(int(i) for i in idx)}: candidate {c[tuple(idx)]!r} vs reference {r[tuple(idx)]!r}"
        for idx in worst
    )
    raise AssertionError(
        f"{op}/{output}{' (' + context + ')' if context else ''}: {int(unexplained.sum())} element(s) out of "
        f"{bad.size} differ from the reference beyond atol={tol.atol:g}, rtol={tol.rtol:g}, and "
        f"{int(excused.sum())} ambiguous element(s) differ (at most {cap} allowed). Examples: {examples}. "
        f"[{replay_hint()}]"
    )
