"""``leap-go2``: train and evaluate the Go2 locomotion policy π_loco (§12, §13).

    leap-go2 train-loco --preset cpu [--iterations N] [--time-budget-s S] [--out DIR]
    leap-go2 eval-loco --policy leap/go2/data/pi_loco.pt [--episodes K] [--out DIR]

(``python -m leap.go2.cli`` until the console script is installed.)
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from typing import Literal

import tyro


def train_loco(
    preset: Literal["smoke", "cpu", "gpu"] = "cpu",
    iterations: int | None = None,
    time_budget_s: float = math.inf,
    out: str | None = None,
    num_envs: int | None = None,
    sim: str | None = None,
    device: str | None = None,
    seed: int = 0,
) -> None:
    """Train π_loco with PPO; resumes from <out>/checkpoint.pt if present.

    Args:
        preset: smoke (4 envs, 1 iteration), cpu (64 envs, 2 threads), gpu (4096 envs, MuJoCo Warp on CUDA).
        iterations: Total iterations of the run, counting resumed ones (default: the preset's).
        time_budget_s: Stop after this much wall time in this invocation [s] (checkpoint first).
        out: Run directory (default: the preset's).
        num_envs: Override the number of parallel environments.
        sim: Override the simulator: cpu (mujoco.rollout threads; the smoke/cpu presets'), warp:cuda:0
            (MuJoCo Warp on CUDA; the gpu preset's), warp:cpu (MuJoCo Warp on Warp's CPU device, for
            debugging the GPU path without a GPU), warp (Warp's default device).
        device: Override the torch device of the policy and the PPO update: cpu (the smoke/cpu presets'),
            cuda (the gpu preset's), cuda:N.
        seed: Seed of the environment and torch.
    """
    from leap.go2.train import preset as make_preset
    from leap.go2.train import train

    cfg = make_preset(preset)
    over: dict = {"time_budget_s": time_budget_s, "seed": seed}
    if iterations is not None:
        over["iterations"] = iterations
    if out is not None:
        over["out"] = out
    if device is not None:
        over["device"] = device
    env_over: dict = {"seed": seed}
    if num_envs:
        env_over["num_envs"] = num_envs
    if sim is not None:
        env_over["device"] = sim
    env = dataclasses.replace(cfg.env, **env_over)
    cfg = dataclasses.replace(cfg, env=env, **over)
    record = train(cfg)
    print(json.dumps(record))


def eval_loco(
    policy: str = "",
    episodes: int = 4,
    duration_s: float = 8.0,
    out: str = "out/go2/eval",
    speed: float = 0.8,
    seed: int = 0,
    render: bool = True,
) -> None:
    """Evaluate π_loco on CPU MuJoCo: tracking error, falls (§12), success over pits/planks/steps.

    Args:
        policy: Policy file (default: the packaged leap/go2/data/pi_loco.pt).
        episodes: Episodes per test (flat tracking and each terrain).
        duration_s: Episode length [s].
        out: Directory for eval.json and the gait image.
        speed: Forward command on the terrain courses [m/s].
        seed: Seed.
        render: Draw the gait strip (rendered with MUJOCO_GL=egl, which is the default here; a matplotlib
            trajectory plot when no OpenGL context can be made).
    """
    import os

    # Offscreen rendering needs an OpenGL platform chosen before MuJoCo is imported: EGL works headless.
    os.environ.setdefault("MUJOCO_GL", "egl")
    from leap.go2.evaluate import evaluate

    result = evaluate(
        policy or None,
        episodes=episodes,
        duration_s=duration_s,
        out=out,
        speed=speed,
        seed=seed,
        render=render,
    )
    print(json.dumps(result, indent=1))


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``leap-go2``."""
    tyro.extras.subcommand_cli_from_dict(
        {"train-loco": train_loco, "eval-loco": eval_loco},
        args=sys.argv[1:] if argv is None else argv,
        prog="leap-go2",
        description="Train and evaluate the Unitree Go2 locomotion policy π_loco (SPEC §12, §13).",
    )


if __name__ == "__main__":
    main()
