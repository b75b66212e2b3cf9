"""``leap-go2``: train and evaluate the Go2 locomotion policy π_loco (§12, §13), and the full-body
navigation evaluation (§12 "Full body", Table II).

    leap-go2 train-loco --preset cpu [--iterations N] [--time-budget-s S] [--out DIR]
    leap-go2 eval-loco --policy leap/go2/data/pi_loco.pt [--episodes K] [--out DIR]
    leap-go2 compare-loco run/checkpoint.pt leap/go2/data/pi_loco.pt [--episodes K] [--out DIR]
    leap-go2 eval-nav [--checkpoint shipped:active ...] [--loco-policy PATH] [--families islands ...]

(``python -m leap.go2.cli`` until the console script is installed.)
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from typing import Any, Literal, NoReturn

import tyro


def _usage_error(command: str, message: str) -> NoReturn:
    """Print ``leap-go2 <command>: error: <message>`` to stderr and exit with status 2 (argparse's)."""
    print(f"leap-go2 {command}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _check_sim(command: str, sim: str) -> None:
    """The optional packages simulation ``sim`` ('cpu', 'warp', 'warp:cuda:0', ...) needs, installed, or
    ``CLIError`` naming the flag and the fix."""
    from leap import cli_checks as cc

    cc.check_module("mujoco", needed_by=f"{command} (MuJoCo simulation)")
    if sim.startswith("warp"):
        for module in ("warp", "mujoco_warp"):
            cc.check_module(module, needed_by=f"--sim {sim}", alternative="pass --sim cpu")


def train_loco(
    preset: Literal["smoke", "cpu", "gpu"] = "cpu",
    iterations: int | None = None,
    time_budget_s: float = math.inf,
    out: str | None = None,
    num_envs: int | None = None,
    sim: str | None = None,
    device: str | None = None,
    entropy_coef: float | None = None,
    seed: int = 0,
) -> None:
    """Train π_loco with PPO; resumes from <out>/checkpoint.pt if present.

    Args:
        preset: smoke (4 envs, 1 iteration), cpu (64 envs, 2 threads), gpu (4096 envs, MuJoCo Warp on CUDA).
        iterations: Total iterations of the run, counting resumed ones (default: the preset's).
        time_budget_s: Start no new iteration after this much wall time since launch, setup and kernel
            compile included [s]; then checkpoint and export.
        out: Run directory (default: the preset's).
        num_envs: Override the number of parallel environments.
        sim: Override the simulator: cpu (mujoco.rollout threads; the smoke/cpu presets'), warp:cuda:0
            (MuJoCo Warp on CUDA; the gpu preset's), warp:cpu (MuJoCo Warp on Warp's CPU device, for
            debugging the GPU path without a GPU), warp (Warp's default device).
        device: Override the torch device of the policy and the PPO update: cpu (the smoke/cpu presets'),
            cuda (the gpu preset's), cuda:N.
        entropy_coef: Override PPO's entropy bonus (rsl_rl's 0.01; docs/go2.md discusses lowering it).
        seed: Seed of the environment and torch.
    """
    from leap.go2.train import check_config, train
    from leap.go2.train import preset as make_preset

    try:  # config errors: one line and exit status 2, before anything is built
        cfg = _train_config(
            make_preset(preset), iterations, time_budget_s, out, num_envs, sim, device, entropy_coef, seed
        )
        check_config(cfg)
        from leap import cli_checks as cc

        cc.check_device(cfg.device)
        _check_sim("train-loco", cfg.env.device)
        cc.check_output_dir(cfg.out, flag="--out")
    except ValueError as e:
        _usage_error("train-loco", str(e))
    from leap.learn.checkpoint import CheckpointError

    try:
        record = train(cfg)
    except CheckpointError as e:  # <out>/checkpoint.pt unreadable or foreign: one line, nothing trained
        _usage_error("train-loco", str(e))
    print(json.dumps(record))


def _train_config(
    cfg: Any,
    iterations: int | None,
    time_budget_s: float,
    out: str | None,
    num_envs: int | None,
    sim: str | None,
    device: str | None,
    entropy_coef: float | None,
    seed: int,
) -> Any:
    """The preset ``cfg`` (a ``leap.go2.train.TrainConfig``) with train-loco's overrides applied;
    ``ValueError`` naming the option on a bad one."""
    over: dict = {"time_budget_s": time_budget_s, "seed": seed}
    if iterations is not None:
        over["iterations"] = iterations
    if out is not None:
        over["out"] = out
    if device is not None:
        over["device"] = device
    if entropy_coef is not None:
        if not entropy_coef >= 0:
            raise ValueError(f"--entropy-coef must be ≥ 0, got {entropy_coef}")
        over["ppo"] = dataclasses.replace(cfg.ppo, entropy_coef=entropy_coef, entropy_coef_final=entropy_coef)
    env_over: dict = {"seed": seed}
    if num_envs:
        env_over["num_envs"] = num_envs
    if sim is not None:
        env_over["device"] = sim
    env = dataclasses.replace(cfg.env, **env_over)
    return dataclasses.replace(cfg, env=env, **over)


def eval_loco(
    policy: str = "",
    episodes: int = 4,
    duration_s: float = 8.0,
    out: str = "out/go2/eval",
    speed: float = 0.8,
    seed: int = 0,
    render: bool = True,
    course_difficulties: tuple[float, ...] = (),
    courses: tuple[Literal["pits", "planks", "steps"], ...] = ("pits", "planks", "steps"),
) -> None:
    """Evaluate π_loco on CPU MuJoCo: tracking error, falls (§12), success over pits/planks/steps.

    Args:
        policy: Policy file, or a train-loco checkpoint.pt (default: the packaged leap/go2/data/pi_loco.pt).
        episodes: Episodes per test (flat tracking and each terrain).
        duration_s: Episode length [s].
        out: Directory for eval.json and the gait image.
        speed: Forward command on the terrain courses [m/s].
        seed: Seed.
        render: Draw the gait strip (rendered with MUJOCO_GL=egl, which is the default here; a matplotlib
            trajectory plot when no OpenGL context can be made).
        course_difficulties: Also run the courses at these difficulties in [0, 1] (0: the easiest
            training row, 1: the hardest; the courses proper are at 0.5).
        courses: Terrain courses to run (all three by default).
    """
    import os

    # Offscreen rendering needs an OpenGL platform chosen before MuJoCo is imported: EGL works headless.
    os.environ.setdefault("MUJOCO_GL", "egl")
    from leap import cli_checks as cc
    from leap.go2.evaluate import check_eval_args, evaluate, load_policy

    try:  # argument and policy-file errors: one line and exit status 2, before any simulation
        _check_sim("eval-loco", "cpu")
        cc.check_output_dir(out, flag="--out")
        check_eval_args(episodes=episodes, duration_s=duration_s, course_difficulties=course_difficulties)
        load_policy(policy or None)
    except (ValueError, FileNotFoundError) as e:
        _usage_error("eval-loco", str(e))

    result = evaluate(
        policy or None,
        episodes=episodes,
        duration_s=duration_s,
        out=out,
        speed=speed,
        seed=seed,
        render=render,
        course_difficulties=course_difficulties,
        courses=tuple(courses),
    )
    print(json.dumps(result, indent=1))


def compare_loco(
    policies: tyro.conf.Positional[tuple[str, ...]],
    episodes: int = 6,
    duration_s: float = 8.0,
    out: str = "out/go2/compare",
    speed: float = 0.8,
    seed: int = 1,
    course_difficulties: tuple[float, ...] = (0.0, 0.25, 0.75, 1.0),
    courses: tuple[Literal["pits", "planks", "steps"], ...] = ("pits", "planks", "steps"),
) -> None:
    """Evaluate several π_loco policies on the same tests and write one comparison table.

    Each policy (a policy file or a train-loco checkpoint.pt) runs ``eval-loco`` without the gait
    image into <out>/<k>_<name>/eval.json; the table goes to <out>/comparison.md and stdout.

    Args:
        policies: Policy files or train-loco checkpoints, one row each (the first is usually the baseline).
        episodes: Episodes per test (flat tracking and each terrain).
        duration_s: Episode length [s].
        out: Output directory.
        speed: Forward command on the terrain courses [m/s].
        seed: Seed (the same for every policy).
        course_difficulties: Course difficulties in [0, 1] beside the courses proper at 0.5.
        courses: Terrain courses to run.
    """
    from pathlib import Path

    from leap import cli_checks as cc
    from leap._io import write_text_atomic
    from leap.go2.evaluate import check_eval_args, comparison_table, evaluate, load_policy

    try:  # every file is read before the first simulation, so a typo in the last one costs nothing
        if not policies:
            raise ValueError("policies: give at least one policy file or checkpoint")
        _check_sim("compare-loco", "cpu")
        cc.check_output_dir(out, flag="--out")
        check_eval_args(episodes=episodes, duration_s=duration_s, course_difficulties=course_difficulties)
        for p in policies:
            load_policy(p)
    except (ValueError, FileNotFoundError) as e:
        _usage_error("compare-loco", str(e))
    rows = []
    for k, p in enumerate(policies):
        path = Path(p)
        name = path.stem if path.stem not in ("policy", "checkpoint") else f"{path.parent.name}/{path.stem}"
        r = evaluate(
            p,
            episodes=episodes,
            duration_s=duration_s,
            out=Path(out) / f"{k}_{path.stem}",
            speed=speed,
            seed=seed,
            render=False,
            course_difficulties=course_difficulties,
            courses=tuple(courses),
        )
        rows.append((name, r))
        print(f"compare-loco: {k + 1}/{len(policies)} {p}", file=sys.stderr, flush=True)
    table = comparison_table(rows)
    write_text_atomic(Path(out) / "comparison.md", table)
    print(table, end="")


Family = Literal["islands", "crests", "pillars", "bridges", "decoys"]


def eval_nav(
    checkpoint: tuple[str, ...] = (),
    loco_policy: str = "",
    families: tuple[Family, ...] = ("islands", "crests", "pillars", "bridges", "decoys"),
    layouts: int = 20,
    episodes: int = 6,
    difficulty: tuple[float, ...] = (1.0,),
    eval_seed: int = 0,
    max_steps: int | None = None,
    backend: str | None = None,
    nthread: int = 1,
    threads: int = 1,
    workers: int = 1,
    out: str = "out/go2/eval-nav",
    quiet: bool = False,
) -> None:
    """Full-body evaluation (§12, Table II): navigation policies, unchanged, steering the Go2 in MuJoCo.

    Each layout's episodes run as one batch of Go2s on that layout's MjModel; writes table.md and
    results.json (every episode) to --out. A quick pipeline check on the 2-core box:
    ``--checkpoint shipped:active --layouts 1 --episodes 2 --families islands --max-steps 100``.

    Args:
        checkpoint: Navigation policy files (leap-train checkpoints or policy files; shipped:<variant> for a
            packaged one of the cpu set, shipped:paper/<variant> of the GPU-trained paper set), one per
            variant and/or training seed; default: the four policies of the cpu set.
        loco_policy: π_loco policy file (default: the packaged leap/go2/data/pi_loco.pt).
        families: Terrain families.
        layouts: Held-out layouts per family (seeds 1_000_000 + k, as leap-eval's).
        episodes: Episodes per layout (one batch of Go2s).
        difficulty: Spawn distance d ∈ [0, 1] along the waypoint chain (1: Table II's protocol; small
            d starts next to the goal, as leap-eval's robustness sweep). Several values run one after
            the other into <out>/d<d>/, and <out>/robustness.md tabulates success against d.
        eval_seed: Base seed of the episode randomisation.
        max_steps: Cap per episode [control steps, 0.1 s] for quick runs (capped episodes count as
            timeouts); default: the §5 time budget alone.
        backend: leap backend of raycast and belief maps (default: each policy's own).
        nthread: MuJoCo rollout threads per batch.
        threads: Torch intra-op threads (0: torch's default).
        workers: Processes running layout batches side by side (one per core; the outcomes do not
            depend on it).
        out: Output directory.
        quiet: No progress lines.
    """
    from leap._heap import bound_heap_fragmentation

    bound_heap_fragmentation()
    from pathlib import Path

    import torch

    from leap import cli_checks as cc
    from leap._io import write_text_atomic
    from leap.go2.fullbody import FullBodyEvalConfig, main_eval_nav, markdown_table, robustness_table

    try:  # the backend, output folder and packages: one line and exit status 2, before anything is built
        _check_sim("eval-nav", "cpu")
        if backend is not None:
            cc.check_backend(backend)
        if threads < 0:
            raise ValueError(f"--threads must be ≥ 0, got {threads}")
        cc.check_output_dir(out, flag="--out")
    except ValueError as e:
        _usage_error("eval-nav", str(e))
    if threads > 0:
        torch.set_num_threads(threads)
    try:  # every difficulty is checked before the first episode
        if not difficulty:
            raise ValueError("difficulty: give at least one spawn distance in [0, 1]")
        configs = [
            FullBodyEvalConfig(
                families=tuple(families),
                layouts=layouts,
                episodes=episodes,
                difficulty=d,
                eval_seed=eval_seed,
                backend=backend,
                max_steps=max_steps,
                nthread=nthread,
                workers=workers,
            )
            for d in difficulty
        ]
        sweep = []
        for cfg in configs:
            where = Path(out) if len(configs) == 1 else Path(out) / f"d{cfg.difficulty:g}"
            summary, paths = main_eval_nav(
                checkpoints=list(checkpoint),
                loco_policy=loco_policy or None,
                config=cfg,
                out=where,
                quiet=quiet,
            )
            print(markdown_table(summary, cfg.families, config=cfg))
            for k, p in paths.items():
                print(f"{k}: {p}")
            sweep.append((cfg.difficulty, summary))
    except (ValueError, FileNotFoundError) as e:
        _usage_error("eval-nav", str(e))
    if len(sweep) > 1:
        table = robustness_table(sweep)
        write_text_atomic(Path(out) / "robustness.md", table)
        print(table, end="")
        print(f"robustness: {Path(out) / 'robustness.md'}")


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``leap-go2``."""
    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()
    tyro.extras.subcommand_cli_from_dict(
        {
            "train-loco": train_loco,
            "eval-loco": eval_loco,
            "compare-loco": compare_loco,
            "eval-nav": eval_nav,
        },
        args=sys.argv[1:] if argv is None else argv,
        prog="leap-go2",
        description="Train and evaluate the Unitree Go2 locomotion policy π_loco (SPEC §12, §13); "
        "evaluate navigation policies steering the Go2 in MuJoCo (§12 full body, Table II).",
    )


if __name__ == "__main__":
    main()
