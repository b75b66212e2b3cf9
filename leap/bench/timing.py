"""Timing with device synchronisation, and a description of the machine."""

from __future__ import annotations

import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata


def synchronize(device: str) -> None:
    """Wait for all queued work on ``device`` (torch and Warp streams alike)."""
    if device.startswith("cuda"):
        import torch

        torch.cuda.synchronize(device)
        try:
            import sys

            if "warp" in sys.modules:
                sys.modules["warp"].synchronize()
        except Exception:  # warp not initialised on this device
            pass


@dataclass(frozen=True)
class Timing:
    """Wall-clock statistics of one measured call [ms]."""

    median_ms: float
    p25_ms: float
    p75_ms: float
    min_ms: float
    repeats: int

    @property
    def spread_ms(self) -> float:
        """Interquartile range [ms]."""
        return self.p75_ms - self.p25_ms


def measure(fn: Callable[[], object], *, device: str, warmup: int = 3, repeats: int = 10) -> Timing:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls, synchronising the device."""
    if repeats < 1:
        raise ValueError(f"repeats must be ≥ 1, got {repeats}")
    for _ in range(max(0, warmup)):
        fn()
    synchronize(device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        synchronize(device)
        samples.append((time.perf_counter() - t0) * 1e3)
    q = statistics.quantiles(samples, n=4) if len(samples) > 1 else [samples[0]] * 3
    return Timing(
        median_ms=statistics.median(samples), p25_ms=q[0], p75_ms=q[2], min_ms=min(samples), repeats=repeats
    )


def machine_info(device: str) -> dict[str, str]:
    """Device name, CPU, and versions of the libraries a result depends on."""
    info = {
        "device": device,
        "cpu": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    try:
        import os

        info["cpu_count"] = str(os.cpu_count())
    except Exception:
        pass
    if device.startswith("cuda"):
        import torch

        info["gpu"] = torch.cuda.get_device_name(device)
    for pkg in ("leap-nav", "numpy", "torch", "taichi", "warp-lang", "mujoco-warp"):
        try:
            info[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return info
