"""How much does the policy's action noise alone cost? The privileged chain planner with Gaussian
noise of std σ added to its raw actions, as PPO samples them, on held-out layouts.

    python tools/planner_noise.py --families islands crests decoys --difficulty 0.3 \\
        --sigmas 0 0.3 0.5 0.8 1.0 --layouts 4 --episodes 4 [--json out.json]

The planner (:class:`leap.learn.planner.ChainPlanner`) steers along the true φ's waypoint chain,
so its success with σ = 0 is what the body can do; its success at the σ a policy trains with
bounds what that noise alone costs a controller that corrects its course every step. Tiles are
the held-out layouts at the paper's 0.025 m (cached; ``--resolution`` for others); the camera is
40 × 24 px, since the planner's body never reads it. Each row plays one episode; the table gives
success, fall and timeout shares per family and σ. docs/training.md ("Action noise on the narrow
crossings").
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn.config import paper
from leap.learn.env import NavEnv, TilePool
from leap.learn.planner import ChainPlanner, PlannerConfig
from leap.terrain.cache import load_or_solve_many

OUTCOMES = ("success", "fall", "timeout")


def noisy_planner_outcomes(
    family: str,
    difficulty: float,
    sigmas: list[float],
    layouts: int,
    episodes: int,
    *,
    seed: int = 0,
    resolution: float = 0.025,
    backend: str = "taichi",
) -> dict[float, dict[str, float]]:
    """Outcome shares (success, fall, timeout) of the noisy planner per σ on ``layouts`` held-out
    layouts of ``family`` at ``resolution`` [m], one episode per row and ``episodes`` rows per layout."""
    req = [(family, C.HELDOUT_SEED_OFFSET + k) for k in range(layouts)]
    tiles = load_or_solve_many(req, resolution=resolution, backend=backend, device="cpu")
    pool = TilePool.from_tiles(tiles, backend=backend)
    rows = [(s, k) for s in sigmas for k in range(layouts) for _ in range(episodes)]
    n = len(rows)
    cfg = replace(
        paper("active").env_config(),
        num_envs=n,
        camera=Intrinsics(width=40, height=24),
        initial_difficulty=difficulty,
        curriculum_step=0.0,
    )
    env = NavEnv(
        cfg,
        pool,
        backend=backend,
        device="cpu",
        seed=seed,
        tile_assignment=torch.tensor([k for _, k in rows]),
    )
    obs = env.reset()
    planner = ChainPlanner(PlannerConfig(gaze="active"))
    planner.reset(env, torch.ones(n, dtype=torch.bool))
    sigma = torch.tensor([s for s, _ in rows])[:, None]
    noise = torch.Generator().manual_seed(seed)
    outcome: list[str | None] = [None] * n
    for _ in range(int(env.budget.max()) + 1):
        action = planner.act(env, obs) + sigma * torch.randn(n, 4, generator=noise)
        obs, _, _, _, info = env.step(action)
        done = info["done"]
        if done.any():
            planner.reset(env, done)
            for i in torch.nonzero(done)[:, 0].tolist():
                if outcome[i] is None:  # each row's first episode
                    outcome[i] = next(k for k in OUTCOMES if info[k][i])
        if all(o is not None for o in outcome):
            break
    shares = {}
    for s in sigmas:
        mine = [o for o, r in zip(outcome, rows, strict=True) if r[0] == s]
        shares[s] = {k: mine.count(k) / len(mine) for k in OUTCOMES}
    return shares


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--families", nargs="+", default=["islands", "crests", "decoys"], choices=C.FAMILIES)
    p.add_argument("--difficulty", type=float, default=0.3)
    p.add_argument("--sigmas", nargs="+", type=float, default=[0.0, 0.3, 0.5, 0.8, 1.0])
    p.add_argument("--layouts", type=int, default=4)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resolution", type=float, default=0.025, help="tile resolution [m]")
    p.add_argument("--backend", default="taichi", choices=("numpy", "taichi", "warp"))
    p.add_argument("--json", help="also write the shares as JSON")
    a = p.parse_args(argv)
    if not 0.0 <= a.difficulty <= 1.0:
        p.error(f"--difficulty must be in [0, 1], got {a.difficulty}")
    if a.layouts < 1 or a.episodes < 1:
        p.error(f"--layouts and --episodes must be ≥ 1, got {a.layouts} and {a.episodes}")
    if not a.resolution > 0:
        p.error(f"--resolution must be > 0 m, got {a.resolution}")
    if any(s < 0 for s in a.sigmas):
        p.error(f"--sigmas must be ≥ 0, got {a.sigmas}")
    torch.set_num_threads(1)
    result = {}
    print(
        f"| family | σ | success | fall | timeout |  (d = {a.difficulty}, {a.layouts} × {a.episodes} episodes)"
    )
    print("|---|---|---|---|---|")
    opts = {"seed": a.seed, "resolution": a.resolution, "backend": a.backend}
    for family in a.families:
        shares = noisy_planner_outcomes(family, a.difficulty, a.sigmas, a.layouts, a.episodes, **opts)
        result[family] = {str(s): v for s, v in shares.items()}
        for s, v in shares.items():
            print(
                f"| {family} | {s:g} | " + " | ".join(f"{100 * v[k]:.0f} %" for k in OUTCOMES) + " |",
                flush=True,
            )
    if a.json:
        from leap._io import write_text_atomic

        write_text_atomic(a.json, json.dumps({"difficulty": a.difficulty, "shares": result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
