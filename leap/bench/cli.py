"""``leap-bench``: throughput of leap's operations against the ray-caster design IsaacLab uses.

Sub-benchmarks (``leap-bench raycast --help`` etc.), one module of :mod:`leap.bench` each:

* ``raycast`` — per backend and per terrain family: ms per full depth pass, rays/s, and the ratio to
  the Warp mesh-BVH baselines (the exact column mesh, and IsaacLab's heightfield triangulation)
  and, with ``--baselines … mjwarp``, to MuJoCo Warp's ``rays`` on the same tiles as hfields, with
  ray-by-ray agreement checks (column-mesh baseline vs our depths, mjwarp vs the heightfield mesh);
* ``accel`` — the raycast per acceleration configuration of the taichi and warp backends;
* ``eikonal`` — tiles/s of the cost-to-go solve at 640 × 400;
* ``tiles`` — whole tile solves (feasibility, cost fields, φ, chains) serial and in worker processes;
* ``belief`` — env-updates/s of the two-scale belief update and views;
* ``env`` — environment steps/s of :class:`leap.learn.env.NavEnv` with random actions;
* ``step`` — NavEnv steps/s on synthetic tiles (no tile solve), or the torch ops and host syncs of one step;
* ``train`` — end-to-end training steps/s of ``leap-train`` (rollout with the policy + PPO update).

Each case warms up, repeats, synchronises the device and reports the median and interquartile
spread. Results go to stdout as a Markdown table and, with ``--json``, to a JSON file with the
device name and library versions.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from types import ModuleType

from leap import cli_checks as cc
from leap._io import write_text_atomic
from leap.bench import accel, belief, eikonal, env, raycast, step, tiles, train
from leap.bench.common import Common, progress_total
from leap.bench.timing import machine_info

CASES: dict[str, ModuleType] = {
    "raycast": raycast,
    "accel": accel,
    "eikonal": eikonal,
    "tiles": tiles,
    "belief": belief,
    "env": env,
    "step": step,
    "train": train,
}
"""Subcommand → its case module (``CONFIG``, ``run``, ``markdown``; optional ``progress_total``, ``check``)."""

PROG = "leap-bench"


def run(kind: str, cfg: Common) -> dict:
    """Run one sub-benchmark; return {'benchmark', 'config', 'machine', 'rows'} and print the table."""
    from tqdm import tqdm

    case = CASES[kind]
    with tqdm(total=progress_total(case, cfg), file=sys.stderr, leave=False) as progress:
        rows = case.run(cfg, progress)
    result = {
        "benchmark": kind,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
        "machine": machine_info(cfg.device),
        "rows": rows,
    }
    md = case.markdown(rows)
    print(f"machine: {json.dumps(result['machine'])}")
    print(md)
    if cfg.json is not None:
        write_text_atomic(cfg.json, json.dumps(result, indent=2, default=str))
    if cfg.markdown is not None:
        write_text_atomic(cfg.markdown, md)
    return result


def check_invocation(kind: str, cfg: Common, argv: list[str] | None = None) -> Common:
    """``cfg`` checked before anything is built, or ``CLIError`` naming the flag and the fix.

    The device must exist and the JSON/Markdown files be writable. Backends that are not installed are
    skipped with a note when they are the default ``--backends`` (an error if none is left), an error
    when named; then the case's own ``check`` (raycast: the baselines, which run on warp)."""
    cc.check_device(cfg.device)
    if cfg.json is not None:
        cc.check_output_file(cfg.json, flag="--json")
    if cfg.markdown is not None:
        cc.check_output_file(cfg.markdown, flag="--markdown")
    prog = f"{PROG} {kind}"
    explicit = cc.flag_given(argv, "--backends")
    keep, skipped = [], []
    for name in dict.fromkeys(cfg.backends):
        try:
            cc.check_backend(name, flag="--backends")
        except cc.CLIError as e:
            if explicit:
                raise
            skipped.append(str(e))
            continue
        keep.append(name)
    if not keep:
        installed = [n for n in cc.FALLBACK_ORDER if cc.backend_problem(n) is None]
        raise cc.CLIError(
            "--backends: none of the default backends ("
            + ", ".join(cfg.backends)
            + ") is installed; install leap-nav[taichi] or leap-nav[warp], or pass --backends "
            + " ".join(installed or ["numpy"])
        )
    for why in skipped:
        cc.note(prog, f"skipping {why}")
    cfg = dataclasses.replace(cfg, backends=tuple(keep))
    case_check = getattr(CASES[kind], "check", None)
    return cfg if case_check is None else case_check(cfg, argv, prog)


def parse_args(argv: list[str] | None = None) -> tuple[str, Common]:
    """(subcommand, its options): tyro over the cases' ``CONFIG`` dataclasses (usage errors exit 2)."""
    import tyro

    configs = {name: case.CONFIG for name, case in CASES.items()}
    cfg = tyro.extras.subcommand_cli_from_dict(
        configs, args=argv, prog=PROG, description=__doc__.split("\n\n")[0]
    )
    return {v: k for k, v in configs.items()}[type(cfg)], cfg


def main(argv: list[str] | None = None) -> None:
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    kind, cfg = parse_args(argv)
    cfg = cc.report(f"{PROG} {kind}", lambda: check_invocation(kind, cfg, argv))
    run(kind, cfg)


if __name__ == "__main__":
    main()
