"""Training curves of leap-train runs as one PNG (and the scalars as JSON).

    python tools/training_curves.py --run passive=runs/passive --run active=runs/active \\
        --out docs/measurements/curves.png [--json curves.json] [--smooth 5] [--title "..."] \
        [--table [--table-steps 1e8,2e8]]

Each ``--run NAME=LOG_DIR`` reads the run's ``metrics.jsonl`` or TensorBoard event files
(:func:`leap.learn.figures.read_training_log`). ``--table`` prints, for each run, a markdown table
of its periodic validation (rows: environment steps; columns: success % ± one standard error at
each validation spawn distance d; :func:`leap.learn.curves.validation_table`), optionally at the
validated steps nearest to ``--table-steps``; with ``--table``, ``--out`` may be left out.
"""

from __future__ import annotations

import argparse
import json
import sys

from leap._io import write_text_atomic
from leap.learn.curves import format_validation_table, validation_table
from leap.learn.evaluate.report import json_safe
from leap.learn.figures import plot_training_curves, read_training_log, save_png


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", action="append", required=True, metavar="NAME=LOG_DIR")
    p.add_argument("--out", help="PNG to write (required unless --table)")
    p.add_argument("--json", help="also write the scalars of every run as JSON")
    p.add_argument("--smooth", type=int, default=1, help="moving-average window [iterations]")
    p.add_argument("--title")
    p.add_argument("--table", action="store_true", help="print each run's validation as a markdown table")
    p.add_argument(
        "--table-steps",
        metavar="STEP,...",
        help="with --table: only the validated steps nearest to these env steps (e.g. 5e7,1e8)",
    )
    args = p.parse_args(argv)
    if not args.out and not args.table:
        p.error("--out is required unless --table is given")
    table_steps = None
    if args.table_steps:
        try:
            table_steps = [float(v) for v in args.table_steps.split(",") if v.strip()]
        except ValueError:
            p.error(f"--table-steps must be comma-separated numbers, got {args.table_steps!r}")
    if args.smooth < 1:
        p.error(f"--smooth must be ≥ 1 iteration, got {args.smooth}")
    runs = {}
    for spec in args.run:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            p.error(f"--run must be NAME=LOG_DIR, got {spec!r}")
        try:
            runs[name] = read_training_log(path)
        except (FileNotFoundError, ImportError) as e:
            print(f"training_curves: error: {e}", file=sys.stderr)
            return 2
    if args.table:
        for name, log in runs.items():
            print(f"### {name}\n\n{format_validation_table(validation_table(log, table_steps))}")
    if args.out:
        save_png(plot_training_curves(runs, title=args.title, smooth=args.smooth), args.out)
    if args.json:  # strict JSON: a scalar missing at an iteration (NaN) becomes null
        write_text_atomic(args.json, json.dumps(json_safe(runs)))
    if args.out:
        print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
