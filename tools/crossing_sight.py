"""Does the policy see the crossing it fails to take? Per episode on held-out layouts: whether the
plank of the first narrow crossing from the goal ever entered the belief maps, how close the body came
to the crossing's outer end, and the outcome.

    python tools/crossing_sight.py --checkpoint shipped:recipe/active --family islands \\
        --difficulty 0.3 --layouts 8 --episodes 2 [--json out.json]

The crossing is the first span of ``tools/chain_narrows.py`` (the chain's points within
``--clearance`` of an infeasible cell, nearest the goal); spawns with d beyond its outer end have to
find and enter it. A plank point counts as *seen* at a step when the stored belief cell holding it has
decayed evidence n ≥ ``--seen`` (one fresh terrain point is n = 1; the fine map forgets with
α = 0.93 per step, the coarse with 0.99, §8). The policy acts with its mean, as in ``leap-eval``.
Each episode gives: outcome; seen in the fine / coarse map at any step (and the first step); the
closest approach [m] of the body to the crossing's outer end; the body's end point's distance to
it. docs/training.md ("Where the curricula stop").
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from leap import constants as C
from leap.backends.numpy.belief import world_cell
from leap.learn.env import TilePool
from leap.learn.evaluate.episodes import PinnedNavEnv, run_batch
from leap.learn.evaluate.runs import load_policy_run
from leap.terrain.cache import load_or_solve_many


def _load_chain_narrows():
    path = Path(__file__).resolve().parent / "chain_narrows.py"
    spec = importlib.util.spec_from_file_location("chain_narrows", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


chain_narrows = _load_chain_narrows()


def crossing_points(solved, clearance: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The chain points (K, 2) over the first narrow span from the goal and the span's outer end (2,),
    or None when the chain has no narrow span."""
    spans = chain_narrows.narrow_spans(solved, clearance)
    if not spans:
        return None
    lo, hi = spans[0]
    d = chain_narrows.spawn_distance(solved)
    on = (d >= lo) & (d <= hi)
    return solved.chain.points[on].astype(np.float64), solved.chain.at_difficulty(hi).astype(np.float64)


def _evidence(state, env_index: int, points: np.ndarray, resolution: float) -> float:
    """The largest decayed count n of the stored belief cells holding ``points`` (0 off the grid)."""
    stats = np.asarray(torch.as_tensor(state.stats[env_index, 0]).cpu())
    origin = np.asarray(torch.as_tensor(state.origin[env_index]).cpu(), np.int64)
    cells = world_cell(points, resolution) - origin
    inside = ((cells >= 0) & (cells < stats.shape[-1])).all(axis=1)
    if not inside.any():
        return 0.0
    return float(stats[cells[inside, 1], cells[inside, 0]].max())


def crossing_sight(
    checkpoint: str,
    family: str,
    difficulty: float,
    layouts: int,
    episodes: int,
    *,
    seed_offset: int = C.HELDOUT_SEED_OFFSET,
    clearance: float = 0.2,
    seen: float = 0.5,
    backend: str = "taichi",
    eval_seed: int = 0,
    max_steps: int | None = None,
) -> list[dict]:
    """One record per episode (``layouts`` × ``episodes`` rows, one batch), in row order."""
    run = load_policy_run(checkpoint)
    req = [(family, seed_offset + k) for k in range(layouts)]
    tiles = load_or_solve_many(req, resolution=run.resolution, backend=backend, device="cpu")
    pool = TilePool.from_tiles(tiles, backend=backend)
    rows = [(k, e) for k in range(layouts) for e in range(episodes)]
    n = len(rows)
    by_layout = [crossing_points(t, clearance) for t in tiles]
    crossings = [by_layout[k] for k, _ in rows]
    cfg = replace(run.env, num_envs=n, initial_difficulty=difficulty, curriculum_step=0.0)
    env = PinnedNavEnv(cfg, pool, pinned=torch.tensor([k for k, _ in rows]), device="cpu", seed=eval_seed)
    env.curriculum.load_state_dict({"difficulty": torch.full((n,), float(difficulty)), "step": 0.0})
    rec = [
        {
            "layout": req[k][1],
            "episode": e,
            "has_crossing": crossings[j] is not None,
            "first_seen_fine": None,
            "first_seen_coarse": None,
            "closest_to_crossing_end": float("inf"),
        }
        for j, (k, e) in enumerate(rows)
    ]
    step = [0]

    def watch(env, running: torch.Tensor) -> None:  # before every control step
        xy = env.xy.numpy().astype(np.float64)
        for j in running.nonzero()[:, 0].tolist():
            if crossings[j] is None:
                continue
            pts, end = crossings[j]
            r = rec[j]
            r["closest_to_crossing_end"] = min(r["closest_to_crossing_end"], float(np.hypot(*(xy[j] - end))))
            for name, scale in (("fine", C.FINE), ("coarse", C.COARSE)):
                key = f"first_seen_{name}"
                if r[key] is None and _evidence(env.beliefs[name], j, pts, scale.resolution) >= seen:
                    r[key] = step[0]
        step[0] += 1

    with torch.no_grad():
        outcomes = run_batch(
            run,
            env,
            run.make_controller(),
            [(family, req[k][1], e) for k, e in rows],
            difficulty=[float(difficulty)] * n,
            max_steps=max_steps,
            on_step=watch,
        )
    for r, o, crossing in zip(rec, outcomes, crossings, strict=True):
        r["outcome"], r["steps"] = o["outcome"], o["steps"]
        if crossing is not None:
            r["end_to_crossing_end"] = float(np.hypot(*(np.asarray(o["end_xy"]) - crossing[1])))
    return rec


def summary(records: list[dict]) -> dict[str, dict[str, float]]:
    """Per outcome: episodes, the share that saw the crossing in the fine / coarse map, and the median
    closest approach to its outer end [m]."""
    out = {}
    for outcome in ("success", "fall", "timeout"):
        rs = [r for r in records if r.get("outcome") == outcome and r["has_crossing"]]
        if not rs:
            continue
        out[outcome] = {
            "episodes": len(rs),
            "seen_fine": sum(r["first_seen_fine"] is not None for r in rs) / len(rs),
            "seen_coarse": sum(r["first_seen_coarse"] is not None for r in rs) / len(rs),
            "median_closest_m": float(np.median([r["closest_to_crossing_end"] for r in rs])),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="shipped:recipe/active")
    p.add_argument("--family", default="islands", choices=C.FAMILIES)
    p.add_argument("--difficulty", type=float, default=0.3)
    p.add_argument("--layouts", type=int, default=8)
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed-offset", type=int, default=C.HELDOUT_SEED_OFFSET, help="first layout's seed")
    p.add_argument("--clearance", type=float, default=0.2, help="narrow below this distance to the edge [m]")
    p.add_argument("--seen", type=float, default=0.5, help="decayed count n that counts as seen")
    p.add_argument("--backend", default="taichi", choices=("numpy", "taichi", "warp"))
    p.add_argument("--max-steps", type=int, default=None, help="cap [control steps] for quick runs")
    p.add_argument("--json", help="also write every episode's record as JSON")
    a = p.parse_args(argv)
    if not 0.0 <= a.difficulty <= 1.0:
        p.error(f"--difficulty must be in [0, 1], got {a.difficulty}")
    if a.layouts < 1 or a.episodes < 1:
        p.error(f"--layouts and --episodes must be ≥ 1, got {a.layouts} and {a.episodes}")
    if not a.clearance > 0 or not a.seen > 0:
        p.error(f"--clearance and --seen must be > 0, got {a.clearance} and {a.seen}")
    if a.max_steps is not None and a.max_steps < 1:
        p.error(f"--max-steps must be ≥ 1, got {a.max_steps}")
    torch.set_num_threads(1)
    records = crossing_sight(
        a.checkpoint,
        a.family,
        a.difficulty,
        a.layouts,
        a.episodes,
        seed_offset=a.seed_offset,
        clearance=a.clearance,
        seen=a.seen,
        backend=a.backend,
        max_steps=a.max_steps,
    )
    print(
        "| outcome | episodes | crossing seen, fine map | coarse map | median closest approach to its end [m] |"
    )
    print("|---|---|---|---|---|")
    for outcome, s in summary(records).items():
        print(
            f"| {outcome} | {s['episodes']} | {100 * s['seen_fine']:.0f} % | {100 * s['seen_coarse']:.0f} % "
            f"| {s['median_closest_m']:.2f} |"
        )
    if a.json:
        from leap._io import write_text_atomic

        write_text_atomic(a.json, json.dumps({"args": vars(a), "episodes": records}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
