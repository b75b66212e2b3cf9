"""Write the training/evaluation record that ships beside a π_loco policy (``leap/go2/data/``).

    python tools/loco_record.py RUN_DIR EVAL_JSON OUT_JSON --policy leap/go2/data/pi_loco.pt \
        --machine "..." --command "..." --preset "..." --verdict "..."

RUN_DIR holds the run's ``train_log.jsonl``; EVAL_JSON is ``leap-go2 eval-loco``'s ``eval.json`` of the
same policy. Log lines after the policy's own iteration (a run resumed after the export) are left
out. The record keeps the run's summary up to the policy (:func:`leap.go2.train.summarize_records`),
the learning curve every 100 iterations, the evaluation, and the stated verdict; it is written
atomically.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from leap.go2.evaluate import load_policy
from leap.go2.train import summarize_records
from leap.learn.evaluate import write_text_atomic

CURVE_KEYS = (
    "iteration",
    "total_steps",
    "wall_s",
    "mean_step_reward",
    "track_err_v",
    "track_err_yaw_rate",
    "falls_per_step",
    "mean_level",
    "action_std",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("eval_json", type=Path)
    ap.add_argument("out_json", type=Path)
    ap.add_argument("--policy", required=True)
    ap.add_argument("--machine", required=True)
    ap.add_argument("--command", required=True)
    ap.add_argument("--preset", required=True)
    ap.add_argument("--verdict", required=True)
    ap.add_argument("--window", type=int, default=100, help="iterations averaged for first/last")
    a = ap.parse_args()
    upto = int(load_policy(a.policy)[1]["record"]["iteration"])
    lines = [json.loads(x) for x in (a.run_dir / "train_log.jsonl").read_text().splitlines() if x.strip()]
    lines = [r for r in lines if r["iteration"] <= upto]
    if not lines or lines[-1]["iteration"] != upto:
        raise SystemExit(f"{a.run_dir}/train_log.jsonl has no line for the policy's iteration {upto}")
    curve = [
        {k: (round(r[k], 4) if isinstance(r.get(k), float) else r.get(k)) for k in CURVE_KEYS}
        for r in lines[::100] + lines[-1:]
    ]
    record = {
        "policy": a.policy,
        "machine": a.machine,
        "command": a.command,
        "preset": a.preset,
        "training": summarize_records(lines, last=a.window),
        "curve_every_100_iterations": curve,
        "evaluation": json.loads(a.eval_json.read_text()),
        "verdict": a.verdict,
    }
    write_text_atomic(a.out_json, json.dumps(record, indent=1) + "\n")
    print(f"wrote {a.out_json}")


if __name__ == "__main__":
    main()
