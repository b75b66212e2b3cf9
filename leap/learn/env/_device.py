"""Small constant tensors made once per device (docs/environment.md "Step cost").

``torch.tensor(data, device=cuda)`` and ``t.new_tensor(data)`` copy from pageable host memory
with ``non_blocking=False``, which synchronises the host with the GPU stream; ``torch.arange``
and ``meshgrid`` are kernel launches. The step path reads its constant vectors and offset grids
from this cache instead, so they cost nothing per step.
"""

from __future__ import annotations

import contextlib
import functools

import torch

__all__ = ["constant", "offset_grid", "plain_tensors"]


@functools.lru_cache(maxsize=256)
def constant(values: tuple, device: torch.device, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The tensor ``torch.tensor(values, dtype, device)``, made once per (values, device, dtype).

    The result is shared: callers must never write to it (every use in the environment is
    out of place).

    Args:
        values: Nested tuples of Python numbers (hashable).
        device: Torch device.
        dtype: Torch dtype.
    """
    with plain_tensors():
        return torch.tensor(values, dtype=dtype, device=device)


@functools.lru_cache(maxsize=64)
def offset_grid(k: int, device: torch.device) -> torch.Tensor:
    """Integer cell offsets of the (2k+1)² square around a cell as coordinate planes, shape
    (2, B), int64: row 0 the x offsets, row 1 the y offsets.

    Candidates are row-major in (dy, dx) — dy outer, dx inner — the order of
    ``meshgrid(off, off, 'ij')`` flattened, so candidate B // 2 is offset (0, 0). Shared: never
    write to it.
    """
    with plain_tensors():
        off = torch.arange(-k, k + 1, device=device)
        oy, ox = torch.meshgrid(off, off, indexing="ij")
        return torch.stack([ox.reshape(-1), oy.reshape(-1)])


def plain_tensors() -> contextlib.ExitStack:
    """Make cached tensors ordinary ones even when first requested under ``inference_mode``
    (an inference tensor could not be used by later autograd-recording code)."""
    stack = contextlib.ExitStack()
    stack.enter_context(torch.inference_mode(False))
    stack.enter_context(torch.no_grad())
    return stack
