"""The training process of the fault-injection test (``test_fault_injection.py``), run as a script:

    python tests/learn/fault_driver.py LOG_DIR ITERATIONS [--resume] [--write-delay S]

Trains the tiny run (``tiny_run.tiny_config``, a checkpoint every iteration, exact resume) on the fake
environment, logging to ``metrics.jsonl`` (TensorBoard hidden); with ``--resume`` it continues from
``LOG_DIR/checkpoint.pt`` when that exists (else starts fresh), removing first the temporary files a
killed write left, as ``leap-train`` does. ``--write-delay S`` stretches every atomic write (before
its ``os.replace``) and every ``metrics.jsonl`` append (between the two halves of the line) by S
seconds, announcing each on stdout (``WRITE <name>``), so the test can kill the process inside one.
"""

from __future__ import annotations

import sys

sys.modules["torch.utils.tensorboard"] = None  # the metrics.jsonl log

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

from fake_env import fake_env_factory  # noqa: E402
from tiny_run import tiny_config  # noqa: E402

import leap._io as io  # noqa: E402
from leap.learn import checkpoint as ckpt  # noqa: E402
from leap.learn import train as T  # noqa: E402


def config(log_dir, iterations: int):
    return tiny_config(log_dir, iterations=iterations, threads=1)


def _announce(what: str) -> None:
    print(f"WRITE {what}", flush=True)


def slow_writes(delay: float) -> None:
    """Stretch atomic writes and metrics.jsonl appends by ``delay`` seconds (module docstring)."""
    atomic_output = io.atomic_output

    @contextmanager
    def slow_atomic_output(path, **kwargs):
        with atomic_output(path, **kwargs) as tmp:
            _announce(Path(path).name)
            yield tmp
            time.sleep(delay)  # written, not yet fsync'ed and moved over the destination

    io.atomic_output = slow_atomic_output  # write_text_atomic (truncate_jsonl's rewrite)
    ckpt.atomic_output = slow_atomic_output  # checkpoints

    def log(self, stats, step):
        line = json.dumps({"step": step, **stats}) + "\n"
        half = len(line) // 2
        _announce("metrics.jsonl")
        f = self._jsonl._file  # the open metrics.jsonl of T._JsonlLog
        f.write(line[:half])
        f.flush()
        time.sleep(delay)  # a kill now leaves a torn last line
        f.write(line[half:])
        f.flush()

    T._MetricLog.log = log


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("log_dir")
    p.add_argument("iterations", type=int)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--write-delay", type=float, default=0.0)
    args = p.parse_args(argv)
    if args.write_delay > 0:
        slow_writes(args.write_delay)
    log_dir = Path(args.log_dir)
    names = (T.CHECKPOINT_NAME, T.COMPACT_CHECKPOINT_NAME, "metrics.jsonl", T.VALIDATION_LOG_NAME)
    io.remove_stale_temps(log_dir, names)
    cfg = config(log_dir, args.iterations)
    ckpt_path = log_dir / T.CHECKPOINT_NAME
    if args.resume and ckpt_path.exists():
        cfg = replace(cfg, resume=str(ckpt_path))
    result = T.train(cfg, env_factory=fake_env_factory)
    print(f"DONE {result.iteration}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
