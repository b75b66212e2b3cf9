"""Array helpers shared by the API boundary: NumPy/torch detection and argument validation.

Validation happens once, at the public boundary (``leap.api``), with messages that name the
argument and the expected shape, dtype and range. Kernels assume valid input.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

_CHECK_FINITE = True


@contextlib.contextmanager
def finite_checks(enabled: bool) -> Iterator[None]:
    """Temporarily enable or disable the data-dependent checks at the API boundary.

    Shape and dtype checks always run. Value checks (finiteness, index and radius ranges, unit
    directions) read every element and, for CUDA tensors, synchronise the device, so a training
    loop or benchmark whose inputs are produced by leap itself may turn them off around its hot
    path.
    """
    global _CHECK_FINITE
    old, _CHECK_FINITE = _CHECK_FINITE, enabled
    try:
        yield
    finally:
        _CHECK_FINITE = old


def value_checks_enabled() -> bool:
    """Whether data-dependent checks run (see :func:`finite_checks`)."""
    return _CHECK_FINITE


def is_torch(x: Any) -> bool:
    """True when ``x`` is a ``torch.Tensor`` (without importing torch if it is not loaded)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def is_array(x: Any) -> bool:
    return isinstance(x, np.ndarray) or is_torch(x)


def dtype_name(x: Any) -> str:
    """'float32', 'int64', 'bool', ... for NumPy arrays and torch tensors alike."""
    if is_torch(x):
        return str(x.dtype).removeprefix("torch.")
    return np.dtype(x.dtype).name


def device_of(x: Any) -> str:
    """'cpu' for NumPy arrays; the torch device string ('cpu', 'cuda:0') for tensors."""
    if is_torch(x):
        return str(x.device)
    return "cpu"


def to_numpy(x: Any) -> np.ndarray:
    """A NumPy view (or host copy for CUDA tensors) of an array or tensor."""
    if is_torch(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _fmt_shape(shape: Sequence[int | str | None]) -> str:
    return "(" + ", ".join("?" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")


def check_array(
    name: str,
    x: Any,
    shape: Sequence[int | str | None],
    dtypes: str | Sequence[str],
    *,
    dims: dict[str, int] | None = None,
    finite: bool = False,
    no_nan: bool = False,
) -> None:
    """Validate one array argument; raise ``TypeError``/``ValueError`` naming it.

    Args:
        name: Argument name used in the message.
        x: The NumPy array or torch tensor.
        shape: Expected shape; an int pins a size, a str names a symbolic size that must agree
            across arguments (recorded in ``dims``), ``None`` accepts any size.
        dtypes: Accepted dtype name(s).
        dims: Symbolic sizes seen so far; updated in place.
        finite: Require every element to be finite (skipped inside ``finite_checks(False)``).
        no_nan: Require no NaN (±inf allowed).
    """
    if not is_array(x):
        raise TypeError(f"{name} must be a numpy.ndarray or torch.Tensor, got {type(x).__name__}")
    dtypes = (dtypes,) if isinstance(dtypes, str) else tuple(dtypes)
    dt = dtype_name(x)
    if dt not in dtypes:
        raise TypeError(f"{name} must have dtype {' or '.join(dtypes)}, got {dt}")
    got = tuple(int(s) for s in x.shape)
    ok = len(got) == len(shape)
    dims = {} if dims is None else dims
    if ok:
        for want, g in zip(shape, got, strict=True):
            if isinstance(want, int) and want != g:
                ok = False
            elif isinstance(want, str):
                if want in dims and dims[want] != g:
                    raise ValueError(
                        f"{name} must have shape {_fmt_shape(shape)} with {want} = {dims[want]} "
                        f"(from an earlier argument), got {got}"
                    )
                dims[want] = g
    if not ok:
        raise ValueError(f"{name} must have shape {_fmt_shape(shape)}, got {got}")
    if (finite or no_nan) and _CHECK_FINITE and dt not in ("bool",) and not dt.startswith(("int", "uint")):
        if is_torch(x):
            import torch

            bad = bool((~torch.isfinite(x)).any()) if finite else bool(torch.isnan(x).any())
        else:
            bad = not bool(np.isfinite(x).all()) if finite else bool(np.isnan(x).any())
        if bad:
            what = "finite (no NaN or inf)" if finite else "free of NaN"
            raise ValueError(f"{name} must be {what}")


def check_same_device(names_values: dict[str, Any]) -> str:
    """All arguments on one device and of one kind (all NumPy or all torch); return the device."""
    kinds = {n: ("torch:" + device_of(v)) if is_torch(v) else "numpy" for n, v in names_values.items()}
    if len(set(kinds.values())) > 1:
        listing = ", ".join(f"{n} is {k}" for n, k in kinds.items())
        raise ValueError(f"arguments must all be NumPy arrays or all torch tensors on one device: {listing}")
    return next(iter(kinds.values()))


def to_float(name: str, value: Any) -> float:
    """``float(value)``, raising a ``TypeError`` that names the argument for a non-number."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or (is_array(value) and value.ndim != 0):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})") from None


def check_positive(name: str, value: float) -> float:
    """Validate a finite number > 0 (e.g. a resolution [m]); return it as a float."""
    value = to_float(name, value)
    if not (value > 0.0 and np.isfinite(value)):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def check_int(name: str, value: Any, *, minimum: int | None = None) -> int:
    """Validate an integer argument (a Python or NumPy integer, not a bool or a float); return it.

    Raises ``TypeError`` for a non-integer (``2.5``, ``"2"``, ``True``) and ``ValueError`` below
    ``minimum``, both naming the argument.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        want = "an integer" if minimum is None else f"an integer ≥ {minimum}"
        raise TypeError(f"{name} must be {want}, got {value!r} ({type(value).__name__})")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be an integer ≥ {minimum}, got {value}")
    return value
