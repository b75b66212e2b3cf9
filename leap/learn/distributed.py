"""Multi-process training helpers (torchrun: one process per GPU; gloo on the CPU for tests).

Data-parallel PPO: every rank steps its own environments (its own seed offset), computes
gradients on its own minibatches, and the gradients are averaged by one flat all-reduce before
clipping and the optimiser step. Because all ranks start from rank 0's parameters and apply the
same averaged gradient with the same optimiser, the parameters stay identical on every rank
(checked in ``tests/learn/test_train.py``). A manual all-reduce is used instead of
``DistributedDataParallel`` because the backward pass is not the only consumer of the gradients
(the grad-norm clip and the NaN check read them) and it composes with ``torch.compile``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True, kw_only=True)
class DistInfo:
    """Where this process sits in the job."""

    rank: int = 0
    """Global rank (0 logs and checkpoints)."""
    world_size: int = 1
    """Number of processes."""
    local_rank: int = 0
    """Rank on this host: the CUDA device index."""

    @property
    def is_main(self) -> bool:
        """True on rank 0."""
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        """True when more than one process takes part."""
        return self.world_size > 1


def init_distributed(device: str) -> DistInfo:
    """Join the process group described by torchrun's environment, if any.

    Reads ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` (and ``MASTER_ADDR``/``MASTER_PORT``); without
    them (a plain ``leap-train``) returns a single-process :class:`DistInfo` and does nothing.
    Uses NCCL for CUDA devices and gloo otherwise.

    Args:
        device: The training device kind ("cpu" or "cuda..."); selects the backend.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    info = DistInfo(
        rank=int(os.environ["RANK"]), world_size=world, local_rank=int(os.environ.get("LOCAL_RANK", "0"))
    )
    if device.startswith("cuda"):
        torch.cuda.set_device(info.local_rank)  # NCCL collectives (and gather_object) use it
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return info


def rank_device(device: str, info: DistInfo) -> torch.device:
    """The device of this rank: ``cuda`` becomes ``cuda:<local_rank>``; others pass through."""
    if device == "cuda" and info.enabled:
        return torch.device("cuda", info.local_rank)
    return torch.device(device)


def broadcast_module(module: nn.Module, info: DistInfo, src: int = 0) -> None:
    """Copy rank ``src``'s parameters and buffers to every rank (no-op for one process)."""
    if not info.enabled:
        return
    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, src)


def all_reduce_gradients(params: list[nn.Parameter], info: DistInfo) -> None:
    """Average the gradients of ``params`` over all ranks with one flat all-reduce.

    Parameters without a gradient contribute zeros (and receive the average), so every rank
    steps the same set of parameters.
    """
    if not info.enabled:
        return
    grads = []
    for p in params:
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        grads.append(p.grad)
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= info.world_size
    offset = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[offset : offset + n].view_as(g))
        offset += n


def all_reduce_mean(x: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean of a tensor over ranks (returns ``x`` itself for one process)."""
    if not info.enabled:
        return x
    y = x.clone()
    dist.all_reduce(y)
    return y / info.world_size


def gather_objects(obj: object, info: DistInfo) -> list[object] | None:
    """Gather a picklable object from every rank on rank 0 (list by rank), None elsewhere."""
    if not info.enabled:
        return [obj]
    out: list[object] | None = [None] * info.world_size if info.is_main else None
    dist.gather_object(obj, out, dst=0)
    return out


def barrier(info: DistInfo) -> None:
    """Wait for every rank (no-op for one process)."""
    if info.enabled:
        dist.barrier()


def shutdown(info: DistInfo) -> None:
    """Leave the process group if this module joined one."""
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()
