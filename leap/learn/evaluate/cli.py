"""The ``leap-eval`` command line (SPEC §12): the argument parser and :func:`main`."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

import torch

from leap import cli_checks as cc
from leap import constants as C
from leap.learn.evaluate.merge import write_merged
from leap.learn.evaluate.protocol import EVAL_ACTIONS, ROBUSTNESS_DIFFICULTIES, EvalConfig, evaluate
from leap.learn.evaluate.report import markdown_table, summarize, write_outputs
from leap.learn.evaluate.runs import (
    PLANNER_CAMERA,
    PLANNER_RESOLUTION,
    SHIPPED_SETS,
    load_policy_run,
    planner_runs,
    shipped_name,
    shipped_policies,
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="leap-eval",
        description="Evaluate LEAP checkpoints (or the scripted planner baseline) on held-out layouts "
        "(SPEC §12): Table I, Fig. 4–6 and every episode's outcome as JSON.",
    )
    p.add_argument(
        "--checkpoint",
        action="extend",
        nargs="+",
        default=[],
        metavar="PATH",
        help="leap-train checkpoints or policy files, one per training seed and/or variant (several "
        "after one flag, or the flag repeated); shipped:<variant> picks a policy shipped in the package, "
        "shipped:paper/<variant> one of the GPU-trained paper-preset set",
    )
    p.add_argument(
        "--shipped",
        nargs="?",
        const="cpu",
        default=None,
        choices=SHIPPED_SETS,
        help="evaluate every policy of a set shipped in the package: cpu (default; the cpu preset, "
        "leap/data/policies) or paper (the GPU-trained paper preset, leap/data/policies/paper)",
    )
    p.add_argument("--planner", action="store_true", help="evaluate the scripted privileged planner baseline")
    p.add_argument(
        "--merge",
        nargs="+",
        default=None,
        metavar="RESULTS",
        help="instead of evaluating: merge earlier leap-eval outputs (--out directories or their "
        "results.json[.gz]) of one protocol, run in shards (other checkpoints, seeds or machines), into "
        "one table, results.json, robustness and gaze figure in --out",
    )
    p.add_argument(
        "--planner-gaze",
        nargs="+",
        default=["passive", "sweep", "active"],
        choices=["passive", "sweep", "active"],
        help="planner gaze modes (rows planner-<gaze>)",
    )
    p.add_argument(
        "--seeds", nargs="+", type=int, default=[0], help="planner seeds (one run per gaze and seed)"
    )
    p.add_argument("--families", nargs="+", default=list(C.FAMILIES), choices=list(C.FAMILIES))
    p.add_argument("--layouts", type=int, default=100, help="held-out layouts per family")
    p.add_argument("--episodes", type=int, default=4, help="episodes per layout and run")
    p.add_argument("--difficulty", type=float, default=1.0, help="spawn distance d of the main protocol")
    p.add_argument(
        "--robustness",
        nargs="*",
        type=float,
        default=list(ROBUSTNESS_DIFFICULTIES),
        help="spawn distances of Fig. 5 (none: skip)",
    )
    p.add_argument(
        "--robustness-layouts",
        type=int,
        default=None,
        help="layouts per family per robustness point (default min(10, layouts))",
    )
    p.add_argument(
        "--robustness-episodes", type=int, default=2, help="episodes per layout per robustness point"
    )
    p.add_argument(
        "--rollout-episodes",
        type=int,
        default=None,
        help="trajectories per family in Fig. 4 (default: episodes)",
    )
    p.add_argument("--resolution", type=float, default=PLANNER_RESOLUTION, help="planner tile resolution [m]")
    p.add_argument(
        "--camera",
        type=int,
        nargs=2,
        default=list(PLANNER_CAMERA),
        metavar=("W", "H"),
        help="planner image size [px] (D435 field of view)",
    )
    p.add_argument(
        "--action",
        default="mean",
        choices=list(EVAL_ACTIONS),
        help="how checkpoints act: mean (the Gaussian mean, deployment; default), sample (mean + "
        "std · N(0, 1) as in training; rows <variant>+sampled) or both (each checkpoint twice, paired "
        "episodes, side by side); the planner is evaluated once",
    )
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=64, help="environments stepped at once")
    p.add_argument(
        "--backend", default=None, help="leap backend: numpy, taichi, warp (default: the checkpoint's)"
    )
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, ...)")
    p.add_argument(
        "--max-steps", type=int, default=None, help="quick-run cap per episode [steps] (counts as timeout)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0: torch's default)")
    p.add_argument("--out", default="out/eval", help="output directory")
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress lines on stderr (one per phase and per finished batch)",
    )
    return p


PROG = "leap-eval"


def check_invocation(args: argparse.Namespace) -> None:
    """Refuse (``CLIError``, one line naming the flag and the fix) what cannot run here before anything
    is loaded or built: an unknown or uninstalled ``--backend``, a ``--device`` this machine
    lacks, an ``--out`` that cannot be created, and sizes that are not positive."""
    if args.backend is not None:
        cc.check_backend(args.backend)
    cc.check_device(args.device)
    for flag in ("layouts", "episodes", "batch_size", "robustness_episodes"):
        if getattr(args, flag) < 1:
            raise cc.CLIError(f"--{flag.replace('_', '-')} must be ≥ 1, got {getattr(args, flag)}")
    for flag in ("robustness_layouts", "rollout_episodes", "max_steps"):  # 0: the default
        if getattr(args, flag) is not None and getattr(args, flag) < 0:
            raise cc.CLIError(f"--{flag.replace('_', '-')} must be ≥ 0, got {getattr(args, flag)}")
    if args.threads < 0:
        raise cc.CLIError(f"--threads must be ≥ 0, got {args.threads}")
    cc.check_output_dir(args.out, flag="--out")


def _installed_backends(runs: list) -> list:
    """``runs`` with each run whose own backend (the one it was trained with; ``--shipped paper``'s is
    warp) is not installed moved to an installed one, with a one-line note on stderr; ``CLIError`` if
    no backend is installed at all."""
    moved: dict[str, str] = {}
    out = []
    for run in runs:
        name = run.backend or cc.default_backend_name()
        if name not in moved:
            why = cc.backend_problem(name)
            if why is None:
                moved[name] = name
            else:
                other = cc.first_available_backend(exclude=[name])
                if other is None:
                    raise cc.CLIError(
                        f"the checkpoints' backend {name} is not available ({why}) and no other is; "
                        f"install leap-nav[{name}] or pass --backend"
                    )
                cc.note(
                    PROG,
                    f"{run.source or run.name} was trained with the {name} backend, which is not "
                    f"available ({why}); evaluating with {other} instead (install leap-nav[{name}] to "
                    f"use it, or choose with --backend)",
                )
                moved[name] = other
        out.append(run if moved[name] == name else dataclasses.replace(run, backend=moved[name]))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``leap-eval``; returns the exit status."""
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    args = _parser().parse_args(argv)
    if args.merge is not None:
        if args.checkpoint or args.shipped or args.planner:
            _parser().error("--merge combines earlier results: give no --checkpoint, --shipped or --planner")
        cc.report(PROG, lambda: cc.check_output_dir(args.out, flag="--out"))
        try:
            paths = write_merged(args.merge, args.out)
        except (ValueError, FileNotFoundError) as e:
            print(f"leap-eval: error: {e}", file=sys.stderr)
            return 2
        print(paths["table"].read_text(encoding="utf-8"), end="")
        for k, p in paths.items():
            print(f"{k}: {p}")
        return 0
    if args.shipped:
        shipped = shipped_policies(args.shipped)
        if not shipped:
            _parser().error(f"--shipped {args.shipped}: this installation ships no policies of that set")
        args.checkpoint = [*args.checkpoint, *(shipped_name(v, args.shipped) for v in shipped)]
    if not args.checkpoint and not args.planner:
        _parser().error("give at least one --checkpoint PATH, --shipped, or --planner")
    cc.report(PROG, lambda: check_invocation(args))
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        cfg = EvalConfig(
            families=tuple(args.families),
            layouts=args.layouts,
            episodes=args.episodes,
            difficulty=args.difficulty,
            robustness=tuple(args.robustness),
            robustness_layouts=args.robustness_layouts or min(10, args.layouts),
            robustness_episodes=args.robustness_episodes,
            rollout_episodes=args.rollout_episodes or args.episodes,
            eval_seed=args.eval_seed,
            batch_size=args.batch_size,
            backend=args.backend,
            device=args.device,
            max_steps=args.max_steps,
            action=args.action,
        )
        runs = [load_policy_run(p, device=args.device) for p in args.checkpoint]
        if args.backend is None:
            runs = _installed_backends(runs)
        if args.planner:
            runs += planner_runs(
                args.planner_gaze, args.seeds, resolution=args.resolution, camera=tuple(args.camera)
            )
        say = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
        result = evaluate(runs, cfg, progress=say)
        paths = write_outputs(result, result.runs, args.out)
    except (ValueError, FileNotFoundError) as e:
        print(f"leap-eval: error: {e}", file=sys.stderr)
        return 2
    print(markdown_table(summarize(result.episodes, cfg.families), cfg.families, config=cfg))
    for k, p in paths.items():
        print(f"{k}: {p}")
    return 0
