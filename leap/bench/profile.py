"""Where one training iteration's time goes: a ``torch.profiler`` trace summarised per phase.

:func:`leap.learn.train.train` marks its phases with ``torch.profiler.record_function``
(:data:`PHASES`). :func:`summarize` reads a Chrome trace that ``torch.profiler`` exported and gives,
per phase and for the whole iteration:

* ``wall_ms``: the phase's host wall time (its ``user_annotation`` span);
* ``kernel_ms``: the summed duration of the device kernels and copies inside that span, and
  ``busy_ms``: the length of their union (kernels of concurrent streams counted once);
* ``idle_ms = wall_ms − busy_ms``: the time the device waited for the host (launch and Python
  overhead, host syncs);
* ``kernels``: how many device kernels ran, ``syncs``: host-side waits for the device
  (``cudaStreamSynchronize``, ``cudaDeviceSynchronize``, ``cudaEventSynchronize``) and
  ``d2h_copies``: device-to-host copies (each one a host wait unless it is asynchronous);

and the operators with the most GPU time. On a CPU the kernel columns are zero and the wall
times still hold.
"""

from __future__ import annotations

import bisect
import gzip
import json
from collections import Counter
from pathlib import Path

PHASES = ("leap.rollout", "leap.returns", "leap.update", "leap.env_step", "leap.policy_act")
"""The ``record_function`` names of :func:`leap.learn.train.train`'s phases: the rollout (which holds
every ``leap.env_step`` and ``leap.policy_act``), the returns and the PPO update."""

_DEVICE_CATS = ("kernel", "gpu_memcpy", "gpu_memset")
_SYNC_CALLS = ("cudaStreamSynchronize", "cudaDeviceSynchronize", "cudaEventSynchronize")


def _union_length(intervals: list[tuple[float, float]]) -> float:
    """Total length covered by a set of [start, end) intervals."""
    total, end = 0.0, -float("inf")
    for a, b in sorted(intervals):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def load_trace(path: str | Path) -> list[dict]:
    """The ``traceEvents`` of a Chrome trace file (``.json`` or ``.json.gz``)."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        data = json.load(f)
    events = data["traceEvents"] if isinstance(data, dict) else data
    if not isinstance(events, list):
        raise ValueError(f"{path}: not a Chrome trace (no traceEvents list)")
    return events


def summarize(events: list[dict], *, top: int = 25) -> dict:
    """Per-phase wall, kernel and idle time of a trace's events (see the module docstring).

    Args:
        events: A Chrome trace's ``traceEvents`` (:func:`load_trace`).
        top: How many operators to list by GPU time.

    Returns:
        ``{"phases": {name: {...}}, "iteration": {...}, "top_ops": [...]}``; times in ms. A phase
        that occurs several times (``leap.env_step``) sums over its occurrences and reports ``count``.
    """
    complete = [e for e in events if e.get("ph") == "X" and "dur" in e]
    device = [
        (float(e["ts"]), float(e["ts"]) + float(e["dur"]), e)
        for e in complete
        if e.get("cat") in _DEVICE_CATS
    ]
    device.sort(key=lambda t: t[0])
    host = [e for e in complete if e.get("cat") in ("cuda_runtime", "cuda_driver")]
    spans: dict[str, list[tuple[float, float]]] = {p: [] for p in PHASES}
    for e in complete:
        if e.get("cat") == "user_annotation" and e.get("name") in spans:
            spans[e["name"]].append((float(e["ts"]), float(e["ts"]) + float(e["dur"])))

    starts = [s for s, _t, _e in device]
    longest = max((t - s for s, t, _e in device), default=0.0)
    host.sort(key=lambda e: float(e["ts"]))
    host_ts = [float(e["ts"]) for e in host]

    def measure(windows: list[tuple[float, float]]) -> dict:
        wall = sum(b - a for a, b in windows)
        pieces, kernels, kernel_us = [], 0, 0.0
        syncs = d2h = 0
        for a, b in windows:
            for s, t, e in device[bisect.bisect_left(starts, a - longest) : bisect.bisect_left(starts, b)]:
                if t <= a:
                    continue
                pieces.append((max(s, a), min(t, b)))
                kernel_us += min(t, b) - max(s, a)
                kernels += e.get("cat") == "kernel"
                d2h += e.get("cat") == "gpu_memcpy" and "DtoH" in e.get("name", "")
            for e in host[bisect.bisect_left(host_ts, a) : bisect.bisect_left(host_ts, b)]:
                syncs += any(name in e.get("name", "") for name in _SYNC_CALLS)
        busy = _union_length(pieces)
        return {
            "count": len(windows),
            "wall_ms": wall / 1e3,
            "kernel_ms": kernel_us / 1e3,
            "busy_ms": busy / 1e3,
            "idle_ms": (wall - busy) / 1e3,
            "kernels": kernels,
            "syncs": syncs,
            "d2h_copies": d2h,
        }

    phases = {name: measure(w) for name, w in spans.items() if w}
    outer = [w for name in ("leap.rollout", "leap.returns", "leap.update") for w in spans[name]]
    per_op: Counter[str] = Counter()
    calls: Counter[str] = Counter()
    for _s, _t, e in device:
        per_op[e.get("name", "?")] += float(e["dur"])
        calls[e.get("name", "?")] += 1
    return {
        "phases": phases,
        "iteration": measure(outer) if outer else {},
        "top_ops": [
            {"name": name[:120], "device_ms": us / 1e3, "calls": calls[name]}
            for name, us in per_op.most_common(top)
        ],
    }


def markdown(summary: dict) -> str:
    """The summary as two Markdown tables (phases, then the operators with the most GPU time)."""
    cols = ("count", "wall_ms", "kernel_ms", "busy_ms", "idle_ms", "kernels", "syncs", "d2h_copies")
    lines = ["| phase | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    rows = dict(summary["phases"])
    if summary.get("iteration"):
        rows["iteration (rollout + returns + update)"] = summary["iteration"]
    for name, row in rows.items():
        cells = [f"{row[c]:.1f}" if isinstance(row[c], float) else str(row[c]) for c in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if summary["top_ops"]:
        lines += ["", "| device op | ms | calls |", "|---|---|---|"]
        lines += [f"| `{o['name']}` | {o['device_ms']:.2f} | {o['calls']} |" for o in summary["top_ops"]]
    return "\n".join(lines) + "\n"
