"""Tests of leap.bench.profile: the per-phase summary of a torch.profiler trace."""

from __future__ import annotations

import gzip
import json

import pytest
import torch
from torch.profiler import record_function

from leap.bench import profile as P


def _x(name, cat, ts, dur, **kw):
    return {"ph": "X", "name": name, "cat": cat, "ts": ts, "dur": dur, **kw}


def test_summary_of_a_hand_made_trace():
    """Wall from the annotation; kernel time summed, busy time as the union (overlaps once), idle the
    rest; syncs and device-to-host copies counted inside the span only."""
    events = [
        _x("leap.rollout", "user_annotation", 0, 100),
        _x("leap.env_step", "user_annotation", 10, 30),
        _x("leap.env_step", "user_annotation", 50, 30),
        _x("leap.update", "user_annotation", 200, 50),
        _x("k1", "kernel", 10, 20),  # inside the first env step
        _x("k2", "kernel", 20, 25),  # overlaps k1 by 10 µs, ends 5 µs after the first step
        _x("Memcpy DtoH (Device -> Pageable)", "gpu_memcpy", 60, 5),
        _x("k1", "kernel", 210, 10),
        _x("k3", "kernel", 300, 10),  # after every span: in no phase
        _x("cudaStreamSynchronize", "cuda_runtime", 62, 1),
        _x("cudaLaunchKernel", "cuda_runtime", 11, 1),
        _x("cudaDeviceSynchronize", "cuda_runtime", 500, 1),
        {"ph": "i", "name": "marker", "ts": 5},
    ]
    s = P.summarize(events, top=2)
    roll, step, upd = s["phases"]["leap.rollout"], s["phases"]["leap.env_step"], s["phases"]["leap.update"]
    assert roll["wall_ms"] == pytest.approx(0.1) and roll["kernel_ms"] == pytest.approx(0.05)
    assert roll["busy_ms"] == pytest.approx(0.04) and roll["idle_ms"] == pytest.approx(0.06)
    assert (roll["kernels"], roll["syncs"], roll["d2h_copies"]) == (2, 1, 1)
    # The env steps: 60 µs of wall; k1 whole, k2 clipped to 20–40, the copy: 35 µs busy.
    assert step["count"] == 2 and step["wall_ms"] == pytest.approx(0.06)
    assert step["busy_ms"] == pytest.approx(0.035) and step["kernel_ms"] == pytest.approx(0.045)
    assert upd["busy_ms"] == pytest.approx(0.01) and upd["syncs"] == 0
    assert s["iteration"]["wall_ms"] == pytest.approx(0.15) and s["iteration"]["kernels"] == 3
    assert [o["name"] for o in s["top_ops"]] == ["k1", "k2"] and s["top_ops"][0]["calls"] == 2
    assert "leap.policy_act" not in s["phases"]  # absent phases are left out
    text = P.markdown(s)
    assert "| leap.env_step | 2 |" in text and "`k1`" in text


def test_trace_files_load_plain_and_gzipped(tmp_path):
    events = [_x("leap.update", "user_annotation", 0, 10)]
    (tmp_path / "t.json").write_text(json.dumps({"traceEvents": events}))
    with gzip.open(tmp_path / "t.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)
    assert P.load_trace(tmp_path / "t.json") == P.load_trace(tmp_path / "t.json.gz") == events
    (tmp_path / "bad.json").write_text(json.dumps({"traceEvents": 3}))
    with pytest.raises(ValueError, match="traceEvents"):
        P.load_trace(tmp_path / "bad.json")


def test_the_bench_profiler_traces_the_last_iteration_only(tmp_path):
    """leap-bench train's profiler: the iterations before the last are not recorded, the last one is,
    and the trace and its summary land in the directory."""
    from leap.bench.train import TrainBench, _profiler

    cfg = TrainBench(device="cpu", backends=("numpy",), profile=tmp_path / "prof")
    with _profiler(cfg, "numpy", "active", skip=2) as step:
        for i in range(3):
            with record_function("leap.update"):
                torch.ones(8).add_(float(i))
            step()
    summary = (tmp_path / "prof" / "numpy-active.profile.md").read_text()
    assert "| leap.update | 1 |" in summary
    assert P.load_trace(tmp_path / "prof" / "numpy-active.trace.json.gz")
    off = TrainBench(device="cpu", backends=("numpy",))
    with _profiler(off, "numpy", "active", skip=2) as step:
        step()
