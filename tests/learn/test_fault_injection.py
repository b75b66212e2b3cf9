"""Fault injection: a tiny training run SIGKILLed at ≥ 20 random moments — during
start-up, resume, rollouts, updates, and inside checkpoint and log writes — and resumed each time ends
with the parameters and ``metrics.jsonl`` records of an uninterrupted run, bit for bit; a corrupted
checkpoint makes ``leap-train --resume`` fail in one line (exit 2) without touching the run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from leap.learn import checkpoint as ckpt

pytestmark = pytest.mark.heavy

DRIVER = Path(__file__).with_name("fault_driver.py")
ITERATIONS = 60
KILLS = 22
WRITE_DELAY = 0.04
TIMING_KEYS = {"steps_per_s", "rollout_s", "update_s"}
"""Logged keys that measure the machine, not the run (excluded from the comparison)."""


def _env() -> dict[str, str]:
    return os.environ | {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _start(log_dir: Path, *, resume: bool, write_delay: float, stderr) -> subprocess.Popen:
    cmd = [sys.executable, str(DRIVER), str(log_dir), str(ITERATIONS)]
    if resume:
        cmd.append("--resume")
    if write_delay:
        cmd += ["--write-delay", str(write_delay)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, env=_env())


def _records(log_dir: Path) -> list[str]:
    """metrics.jsonl's records less the timing keys, as canonical JSON (NaN compares equal)."""
    out = []
    for line in (log_dir / "metrics.jsonl").read_text().splitlines():
        rec = {k: v for k, v in json.loads(line).items() if k not in TIMING_KEYS}
        out.append(json.dumps(rec, sort_keys=True))
    return out


def _kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def _run_killed(log_dir: Path, rng: np.random.Generator, stderr) -> dict[str, int]:
    """Run the driver in ``log_dir`` until it finishes, SIGKILLing it ``KILLS`` times first; returns
    how many kills landed where (``time``: at a random moment; ``<file>``: inside a write of it)."""
    where: dict[str, int] = {}
    kills = 0
    while True:
        proc = _start(log_dir, resume=True, write_delay=WRITE_DELAY, stderr=stderr)
        if kills >= KILLS:  # enough: let it finish
            out, _ = proc.communicate(timeout=300)
            assert proc.returncode == 0, f"the last resume failed (rc {proc.returncode}); see {stderr.name}"
            assert f"DONE {ITERATIONS}" in out
            return where
        mode = rng.choice(["time", "time", "checkpoint.pt", "metrics.jsonl"])
        if mode == "time":  # anywhere: start-up, loading, a rollout, an update, a write
            try:
                proc.wait(timeout=float(rng.uniform(0.2, 4.0)))
            except subprocess.TimeoutExpired:
                _kill(proc)
            else:
                pytest.fail(f"the run finished after {kills} kills; lower ITERATIONS' per-kill progress")
        else:  # inside the n-th write of that file (after its announcement, within the delay)
            nth, seen = int(rng.integers(1, 3)), 0
            for line in proc.stdout:
                if line.strip() == f"WRITE {mode}":
                    seen += 1
                    if seen == nth:
                        time.sleep(float(rng.uniform(0.0, WRITE_DELAY)))
                        _kill(proc)
                        break
            else:
                pytest.fail(f"the run finished after {kills} kills")
        proc.stdout.close()
        kills += 1
        where[mode] = where.get(mode, 0) + 1


def test_sigkill_at_random_moments_resumes_to_a_bit_identical_run(tmp_path):
    ref, run = tmp_path / "reference", tmp_path / "killed"
    with open(tmp_path / "reference.err", "w") as err:
        proc = _start(ref, resume=False, write_delay=0.0, stderr=err)
        out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0 and f"DONE {ITERATIONS}" in out

    with open(tmp_path / "killed.err", "w") as err:
        where = _run_killed(run, np.random.default_rng(26), err)
    assert sum(where.values()) >= 20 and where.get("checkpoint.pt") and where.get("metrics.jsonl"), where

    want, got = ckpt.load_checkpoint(ref / "checkpoint.pt"), ckpt.load_checkpoint(run / "checkpoint.pt")
    assert (got["iteration"], got["global_step"]) == (want["iteration"], want["global_step"])
    assert got["policy"].keys() == want["policy"].keys()
    for k, v in want["policy"].items():
        assert torch.equal(got["policy"][k], v), f"policy[{k!r}] differs from the uninterrupted run's"
    want_log, got_log = _records(ref), _records(run)
    assert len(want_log) == ITERATIONS
    assert got_log == want_log
    assert sorted(p.name for p in run.iterdir()) == sorted(p.name for p in ref.iterdir())  # no stale temps

    # A corrupted checkpoint: leap-train --resume fails in one line, exit 2, and writes nothing.
    path = run / "checkpoint.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    res = subprocess.run(
        [sys.executable, "-m", "leap.learn.train", "--preset", "cpu", "--resume", str(path)],
        capture_output=True,
        text=True,
        env=_env() | {"LEAP_CACHE_DIR": str(tmp_path / "cache")},
        timeout=300,
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("leap-train: error: "), res.stderr
    assert "checksum" in lines[0] and str(path) in lines[0], lines[0]
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
