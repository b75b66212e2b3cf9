"""The ``leap-eval`` command line (SPEC §12): :class:`EvalArgs` (tyro reads its fields as the flags) and :func:`main`."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch

from leap import cli_checks as cc
from leap import constants as C
from leap.learn.evaluate.merge import write_merged
from leap.learn.evaluate.protocol import EVAL_ACTIONS, EvalConfig, evaluate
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

PROG = "leap-eval"

Family = Literal[C.FAMILIES]  # type: ignore[valid-type]
Gaze = Literal["passive", "sweep", "active"]


@dataclass(frozen=True, kw_only=True)
class EvalArgs(EvalConfig):
    """Evaluate LEAP checkpoints (or the scripted planner baseline) on held-out layouts (SPEC §12):
    Table I, Fig. 4–6 and every episode's outcome as JSON.

    The protocol's fields are :class:`EvalConfig`'s; this adds what to evaluate and where to write.
    Nothing is checked when it is built: :func:`check_invocation` checks the command line, and
    :meth:`protocol` builds the (validated) :class:`EvalConfig`."""

    checkpoint: tuple[str, ...] = ()
    """leap-train checkpoints or policy files, one per training seed and/or variant (several after one
    flag, or the flag repeated); shipped:<variant> picks a policy shipped in the package,
    shipped:<set>/<variant> one of another shipped set (paper, recipe)."""
    shipped: Literal[SHIPPED_SETS] | None = None  # type: ignore[valid-type]
    """Evaluate every policy of a set shipped in the package: cpu (``--shipped`` alone; the cpu preset,
    leap/data/policies), paper (the GPU-trained paper preset, leap/data/policies/paper) or recipe (the
    recipe ablation's winning arm, leap/data/policies/recipe)."""
    planner: bool = False
    """Evaluate the scripted privileged planner baseline."""
    merge: tuple[str, ...] | None = None
    """Instead of evaluating: merge earlier leap-eval outputs (--out directories or their
    results.json[.gz]) of one protocol, run in shards (other checkpoints, seeds or machines), into one
    table, results.json, robustness and gaze figure in --out."""
    planner_gaze: tuple[Gaze, ...] = ("passive", "sweep", "active")
    """Planner gaze modes (rows planner-<gaze>)."""
    seeds: tuple[int, ...] = (0,)
    """Planner seeds (one run per gaze and seed)."""
    families: tuple[Family, ...] = C.FAMILIES
    """Terrain families evaluated (§2)."""
    robustness_layouts: int | None = None
    """Held-out layouts per family per robustness point (default min(10, layouts))."""
    rollout_episodes: int | None = None
    """Trajectories per family in Fig. 4 (default: episodes)."""
    action: Literal[EVAL_ACTIONS] = "mean"  # type: ignore[valid-type]
    """How checkpoints act: mean (the Gaussian mean, deployment; default), sample (mean + std · N(0, 1)
    as in training; rows <variant>+sampled) or both (each checkpoint twice, paired episodes, side by
    side); the planner is evaluated once."""
    resolution: float = PLANNER_RESOLUTION
    """Planner tile resolution [m]."""
    camera: tuple[int, int] = PLANNER_CAMERA
    """Planner image size W H [px] (D435 field of view)."""
    threads: int = 1
    """torch intra-op threads (0: torch's default)."""
    out: str = "out/eval"
    """Output directory."""
    quiet: bool = False
    """No progress lines on stderr (one per phase and per finished batch)."""

    def __post_init__(self) -> None:
        """Nothing: the command line is checked by :func:`check_invocation`, the protocol by
        :meth:`protocol` (EvalConfig's own checks)."""

    def protocol(self) -> EvalConfig:
        """The evaluation's :class:`EvalConfig` (0 or unset robustness layouts and rollout episodes:
        their defaults)."""
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(EvalConfig)}
        kw["robustness_layouts"] = self.robustness_layouts or min(10, self.layouts)
        kw["rollout_episodes"] = self.rollout_episodes or self.episodes
        return EvalConfig(**kw)


def _normalized(argv: Sequence[str]) -> list[str]:
    """``argv`` in the form tyro reads: ``--shipped`` without a value means ``--shipped cpu``, and the
    values of repeated ``--checkpoint`` flags are collected after the first one."""
    args = list(argv)
    out: list[str] = []
    paths: list[str] = []
    at = None
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--shipped" and (i + 1 == len(args) or args[i + 1].startswith("-")):
            out += ["--shipped", "cpu"]
        elif a == "--checkpoint" or a.startswith("--checkpoint="):
            if at is None:
                at = len(out)
                out.append("--checkpoint")
            if "=" in a:
                paths.append(a.split("=", 1)[1])
            while i + 1 < len(args) and not args[i + 1].startswith("-"):
                i += 1
                paths.append(args[i])
        else:
            out.append(a)
        i += 1
    if at is not None:
        out[at + 1 : at + 1] = paths
    return out


def parse_args(argv: Sequence[str] | None = None) -> EvalArgs:
    """``leap-eval``'s arguments (tyro over :class:`EvalArgs`; its usage errors exit with status 2)."""
    import tyro

    argv = sys.argv[1:] if argv is None else argv
    return tyro.cli(
        EvalArgs,
        args=_normalized(argv),
        prog=PROG,
        description=" ".join((EvalArgs.__doc__ or "").split("\n\n")[0].split()),
    )


def check_invocation(args: EvalArgs) -> None:
    """Refuse (``CLIError``, one line naming the flag and the fix) what cannot run here before anything
    is loaded or built: an unknown or uninstalled ``--backend``, a ``--device`` this machine
    lacks, an ``--out`` that cannot be created, sizes that are not positive and empty lists."""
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
    for flag in ("families", "planner_gaze", "seeds"):
        if not getattr(args, flag):
            raise cc.CLIError(f"--{flag.replace('_', '-')} needs at least one value")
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
    from leap._heap import bound_heap_fragmentation
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    bound_heap_fragmentation()
    args = parse_args(argv)
    if args.merge is not None:
        if args.checkpoint or args.shipped or args.planner:
            cc.fail(PROG, "--merge combines earlier results: give no --checkpoint, --shipped or --planner")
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
            cc.fail(PROG, f"--shipped {args.shipped}: this installation ships no policies of that set")
        args = dataclasses.replace(
            args, checkpoint=(*args.checkpoint, *(shipped_name(v, args.shipped) for v in shipped))
        )
    if not args.checkpoint and not args.planner:
        cc.fail(PROG, "give at least one --checkpoint PATH, --shipped, or --planner")
    cc.report(PROG, lambda: check_invocation(args))
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        cfg = args.protocol()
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
