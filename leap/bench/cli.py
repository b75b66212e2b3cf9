"""``leap-bench``: throughput of leap's operations against the ray-caster design IsaacLab uses.

Sub-benchmarks (``leap-bench raycast --help`` etc.):

* ``raycast`` — per backend and per terrain family: ms per full depth pass, rays/s, and the ratio to
  the Warp mesh-BVH baselines (the exact column mesh, and IsaacLab's heightfield triangulation)
  and, with ``--baselines … mjwarp``, to MuJoCo Warp's ``rays`` on the same tiles as hfields, with
  ray-by-ray agreement checks (column-mesh baseline vs our depths, mjwarp vs the heightfield mesh);
* ``eikonal`` — tiles/s of the cost-to-go solve at 640 × 400;
* ``tiles`` — whole tile solves (feasibility, cost fields, φ, chains) serial and in worker processes;
* ``belief`` — env-updates/s of the two-scale belief update and views;
* ``env`` — environment steps/s of :class:`leap.learn.env.NavEnv` with random actions;
* ``train`` — end-to-end training steps/s of ``leap-train`` (rollout with the policy + PPO update).

Each case warms up, repeats, synchronises the device and reports the median and interquartile
spread. Results go to stdout as a Markdown table and, with ``--json``, to a JSON file with the
device name and library versions.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from leap import cli_checks as cc
from leap import constants as C
from leap._io import write_text_atomic
from leap.bench.timing import machine_info, measure


def _default_device() -> str:
    try:
        import torch

        return "cuda:0" if torch.cuda.is_available() else "cpu"
    except Exception:
        return "cpu"


@dataclass(frozen=True, kw_only=True)
class Common:
    """Options shared by all sub-benchmarks."""

    device: str = field(default_factory=_default_device)
    """Torch device of the inputs ('cpu', 'cuda:0'); accelerated backends run where their inputs live."""
    backends: tuple[str, ...] = ("taichi", "warp")
    """Backends to measure (any registered name; 'numpy' only at small sizes)."""
    warmup: int = 3
    """Untimed calls before timing (compilation, caches)."""
    repeats: int = 10
    """Timed calls; the median and interquartile range are reported."""
    seed: int = 0
    """Seed of the random inputs."""
    json: Path | None = None
    """Write the results as JSON to this file (atomically)."""
    markdown: Path | None = None
    """Also write the Markdown table to this file."""


@dataclass(frozen=True, kw_only=True)
class RaycastBench(Common):
    """Depth passes: leap backends vs the Warp mesh-BVH baselines, per terrain family."""

    envs: int = 4096
    """Environments (one camera each)."""
    width: int = C.CAMERA_WIDTH
    """Image width [px]."""
    height: int = C.CAMERA_HEIGHT
    """Image height [px]."""
    families: tuple[str, ...] = C.FAMILIES
    """Terrain families (one row each)."""
    tiles_per_family: int = 4
    """Distinct tiles per family; environments are spread over them."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m]."""
    baselines: tuple[Literal["column", "heightfield", "mjwarp"], ...] = ("column", "heightfield")
    """Baselines: Warp BVH over the exact column mesh, over IsaacLab's heightfield triangulation, and
    'mjwarp' (MuJoCo Warp's ``rays`` with a render context; needs the mujoco_warp package)."""
    check_rays: int = 20000
    """Rays compared between our depths and the column-mesh baseline, and between mjwarp and the
    heightfield mesh (0 = skip)."""


@dataclass(frozen=True, kw_only=True)
class EikonalBench(Common):
    """Cost-to-go solves batched over tiles."""

    tiles: int = 500
    """Tiles solved in one batched call (distinct layouts are cycled)."""
    distinct: int = 5
    """Distinct layouts (one per family, cycled) to keep input generation cheap."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m] (0.025 → 640 × 400)."""


@dataclass(frozen=True, kw_only=True)
class TilesBench(Common):
    """Whole tile solves (feasibility, cost fields, batched φ, chains), serial and in worker processes."""

    tiles: int = 40
    """Distinct tiles solved per call (the families cycled, seeds 0, 1, …)."""
    resolution: float = C.TILE_RESOLUTION
    """Heightmap resolution [m] (0.025 → 640 × 400)."""
    workers: tuple[int, ...] = (1, 0)
    """Worker-process counts of the per-tile CPU stages to compare (0: one per core)."""
    repeats: int = 1
    """Timed calls per case (a call solves every tile; no warm-up beyond the first backend call)."""
    warmup: int = 0
    """Untimed calls before timing."""


@dataclass(frozen=True, kw_only=True)
class BeliefBench(Common):
    """Two-scale belief update (scroll, decay, diffusion, scatter) and views."""

    envs: int = 4096
    """Environments."""
    points: int = C.CAMERA_WIDTH * C.CAMERA_HEIGHT
    """Terrain points scattered per environment and step (a full depth image by default)."""


@dataclass(frozen=True, kw_only=True)
class EnvBench(Common):
    """Environment steps with random actions (depth, belief, dynamics, reward, resets)."""

    envs: int = 4096
    """Environments."""
    steps: int = 20
    """Control steps per timed call."""
    width: int = C.CAMERA_WIDTH
    """Image width [px]."""
    height: int = C.CAMERA_HEIGHT
    """Image height [px]."""
    families: tuple[str, ...] = C.FAMILIES
    """One training tile (seed 0) of each family is in the pool."""
    resolution: float = C.TILE_RESOLUTION
    """Tile resolution [m]; tiles are solved (or loaded from the cache) with the measured backend."""


@dataclass(frozen=True, kw_only=True)
class TrainBench(Common):
    """End-to-end training steps/s: ``leap-train`` iterations (rollout + PPO update), per backend."""

    preset: Literal["paper", "cpu"] = "paper"
    """``leap-train`` preset whose network, image, rollout, minibatches and bf16 are timed."""
    variants: tuple[str, ...] = ("active",)
    """Variants (§11; the gaze-less passive/sweep policies have fewer outputs, the same network)."""
    envs: int = 4096
    """Environments (replaces the preset's)."""
    tile_seeds: int = 1
    """Training tiles per family in the pool (the first seeds of the preset's; the pool's size costs
    memory, not time)."""
    compile: bool = False
    """torch.compile the policy forward (``leap-train --compile``); the warm-up iterations compile."""


# ---------------------------------------------------------------------------------------------
def _torch_inputs(device: str, *arrays: np.ndarray):
    import torch

    return tuple(torch.from_numpy(np.ascontiguousarray(a)).to(device) for a in arrays)


def _backend_inputs(backend, device: str, *arrays: np.ndarray):
    """Arrays in the kind the backend takes: torch on ``device`` if it accepts torch, else NumPy."""
    if backend.accepts_torch:
        return _torch_inputs(device, *arrays)
    if not device.startswith("cpu"):
        raise ValueError(f"backend {backend.name!r} runs on NumPy (CPU) only; use --device cpu")
    return arrays


def _agreement(a: np.ndarray, b: np.ndarray, rng: np.random.Generator, count: int) -> float:
    """Fraction of ``count`` randomly drawn rays where two range images agree.

    Agree = both +inf, or both finite with |a − b| ≤ 1e−3 · (1 + a) [m].
    """
    a, b = a.ravel(), b.ravel()
    idx = rng.choice(a.size, size=min(count, a.size), replace=False)
    a, b = a[idx], b[idx]
    both_inf = np.isinf(a) & np.isinf(b)
    fin = np.isfinite(a) & np.isfinite(b)
    diff = np.abs(np.subtract(a, b, out=np.zeros_like(a), where=fin))
    close = fin & (diff <= 1e-3 * (1 + np.where(fin, a, 0)))
    return float(np.mean(both_inf | close))


def _bvh_pass(cfg: RaycastBench, kind: str, heights, tile, origins, rot, dirs, wp_device: str):
    """A mesh-BVH baseline's scene, its torch inputs and one (untimed) depth pass of it."""
    from leap.bench import baseline

    ms = baseline.build_mesh_scene(heights, cfg.resolution, kind=kind, device=wp_device)
    inputs = _torch_inputs(cfg.device, tile, origins, rot, dirs)
    return ms, inputs, baseline.bvh_raycast(ms, *inputs, max_range=C.CAMERA_MAX_RANGE)


def _measure_mjwarp(cfg: RaycastBench, row: dict, heights, tile, origins, rot, dirs, wp_device: str):
    """Time mujoco_warp's full depth pass and its ``rays`` launch alone; return the ranges."""
    import warp as wp

    from leap.bench import mjwarp

    ms = mjwarp.build_mjwarp_scene(
        heights, cfg.resolution, num_envs=len(origins), num_rays=len(dirs), device=wp_device
    )
    t_in, o_in, r_in, d_in = _torch_inputs(cfg.device, tile, origins, rot, dirs)
    out = mjwarp.mjwarp_raycast(ms, t_in, o_in, r_in, d_in, max_range=C.CAMERA_MAX_RANGE)
    call = functools.partial(
        mjwarp.mjwarp_raycast, ms, t_in, o_in, r_in, d_in, max_range=C.CAMERA_MAX_RANGE, out=out
    )
    tm = measure(call, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
    row["bvh_mjwarp_ms"] = tm.median_ms
    row["bvh_mjwarp_iqr_ms"] = tm.spread_ms
    row["bvh_mjwarp_triangles"] = ms.num_triangles
    # The rays launch alone (rays already written): the baseline's lower bound.
    scratch = wp.empty((ms.nworld, ms.num_rays), dtype=float, device=wp_device)
    stream = wp.stream_from_torch(o_in.device) if o_in.is_cuda else None
    tm = measure(
        functools.partial(mjwarp.cast, ms, scratch, stream=stream),
        device=cfg.device,
        warmup=cfg.warmup,
        repeats=cfg.repeats,
    )
    row["mjwarp_rays_only_ms"] = tm.median_ms
    return out


def run_raycast(cfg: RaycastBench, progress) -> list[dict]:
    from leap import get_backend
    from leap._arrays import finite_checks, to_numpy
    from leap.bench import baseline
    from leap.bench.scenes import camera_poses, family_heights
    from leap.camera import Intrinsics

    if "mjwarp" in cfg.baselines:
        from leap.bench.mjwarp import available

        if not available():
            raise SystemExit(
                "leap-bench raycast: the 'mjwarp' baseline needs the mujoco_warp package, which is not "
                "installed (pip install mujoco-warp), or drop 'mjwarp' from --baselines"
            )
    rng = np.random.default_rng(cfg.seed)
    dirs = Intrinsics(width=cfg.width, height=cfg.height).directions()
    rows = []
    wp_device = "cpu" if cfg.device.startswith("cpu") else cfg.device
    for family in cfg.families:
        heights = family_heights(family, cfg.tiles_per_family, resolution=cfg.resolution)
        tile, origins, rot = camera_poses(heights, cfg.resolution, cfg.envs, rng=rng)
        goals = np.zeros((cfg.envs, 4), np.float32)
        rays = cfg.envs * len(dirs)
        row: dict = {"family": family, "envs": cfg.envs, "rays": rays, "tiles": cfg.tiles_per_family}
        ours_ranges = None
        for name in cfg.backends:
            progress.set_description(f"raycast {family} {name}")
            be = get_backend(name)
            h_in, t_in, o_in, r_in, d_in, g_in = _backend_inputs(
                be, cfg.device, heights, tile, origins, rot, dirs, goals
            )
            scene = be.scene(h_in, resolution=cfg.resolution)
            out = be.raycast(scene, t_in, o_in, r_in, d_in, g_in, max_range=C.CAMERA_MAX_RANGE)
            with finite_checks(False):
                call = functools.partial(
                    be.raycast, scene, t_in, o_in, r_in, d_in, g_in, max_range=C.CAMERA_MAX_RANGE, out=out
                )
                tm = measure(
                    call,
                    device=cfg.device,
                    warmup=cfg.warmup,
                    repeats=cfg.repeats,
                )
            row[f"{name}_ms"] = tm.median_ms
            row[f"{name}_iqr_ms"] = tm.spread_ms
            row[f"{name}_grays_per_s"] = rays / tm.median_ms / 1e6
            if ours_ranges is None:
                ours_ranges = to_numpy(out[0])
            progress.update(1)
        base_out = {}
        for kind in cfg.baselines:
            progress.set_description(f"raycast {family} bvh-{kind}")
            if kind == "mjwarp":
                base_out[kind] = to_numpy(
                    _measure_mjwarp(cfg, row, heights, tile, origins, rot, dirs, wp_device)
                )
                progress.update(1)
                continue
            ms, inputs, out = _bvh_pass(cfg, kind, heights, tile, origins, rot, dirs, wp_device)
            call = functools.partial(baseline.bvh_raycast, ms, *inputs, max_range=C.CAMERA_MAX_RANGE, out=out)
            tm = measure(
                call,
                device=cfg.device,
                warmup=cfg.warmup,
                repeats=cfg.repeats,
            )
            row[f"bvh_{kind}_ms"] = tm.median_ms
            row[f"bvh_{kind}_iqr_ms"] = tm.spread_ms
            row[f"bvh_{kind}_triangles"] = ms.num_triangles
            if kind == "column" and ours_ranges is not None and cfg.check_rays:
                row["column_agreement"] = _agreement(ours_ranges, to_numpy(out), rng, cfg.check_rays)
            if kind == "heightfield" and "mjwarp" in cfg.baselines:
                base_out[kind] = to_numpy(out)
            progress.update(1)
        if "mjwarp" in base_out and cfg.check_rays:
            # mujoco_warp's hfield is the heightfield mesh's surface (leap/bench/mjwarp.py): compare to it.
            if "heightfield" not in base_out:
                _, _, hf = _bvh_pass(cfg, "heightfield", heights, tile, origins, rot, dirs, wp_device)
                base_out["heightfield"] = to_numpy(hf)
            row["mjwarp_heightfield_agreement"] = _agreement(
                base_out["heightfield"], base_out["mjwarp"], rng, cfg.check_rays
            )
        for name in cfg.backends:
            for kind in cfg.baselines:
                row[f"speedup_{name}_vs_{kind}"] = row[f"bvh_{kind}_ms"] / row[f"{name}_ms"]
        rows.append(row)
    return rows


def run_eikonal(cfg: EikonalBench, progress) -> list[dict]:
    from leap import get_backend
    from leap._arrays import finite_checks
    from leap.terrain.cost import cost_fields, feasible_mask, goal_mask_for
    from leap.terrain.families import generate

    costs, slopes, goals = [], [], []
    for k in range(cfg.distinct):
        t = generate(C.FAMILIES[k % len(C.FAMILIES)], k, resolution=cfg.resolution)
        feas = feasible_mask(t.heights, resolution=cfg.resolution)
        c, s = cost_fields(t.heights, feas, resolution=cfg.resolution)
        costs.append(c)
        slopes.append(s)
        goals.append(goal_mask_for(t.heights.shape, t.goal_xy, resolution=cfg.resolution))
    reps = [k % cfg.distinct for k in range(cfg.tiles)]
    cost = np.stack([costs[k] for k in reps])
    slope = np.stack([slopes[k] for k in reps])
    goal = np.stack([goals[k] for k in reps])
    rows = []
    for name in cfg.backends:
        progress.set_description(f"eikonal {name}")
        be = get_backend(name)
        c_in, s_in, g_in = _backend_inputs(be, cfg.device, cost, slope, goal)
        info = {}

        def solve():
            res = be.eikonal_solve(c_in, s_in, g_in, resolution=cfg.resolution)  # noqa: B023
            info["sweeps"] = int(np.max(res.sweeps))  # noqa: B023
            info["residual"] = float(np.max(res.residual))  # noqa: B023

        with finite_checks(False):
            tm = measure(solve, device=cfg.device, warmup=min(cfg.warmup, 1), repeats=cfg.repeats)
        rows.append(
            {
                "backend": name,
                "tiles": cfg.tiles,
                "H": cost.shape[1],
                "W": cost.shape[2],
                "ms": tm.median_ms,
                "iqr_ms": tm.spread_ms,
                "tiles_per_s": cfg.tiles / tm.median_ms * 1e3,
                **info,
            }
        )
        progress.update(1)
    return rows


def run_tiles(cfg: TilesBench, progress) -> list[dict]:
    from leap import get_backend
    from leap._arrays import finite_checks
    from leap.terrain.families import generate
    from leap.terrain.solve import per_core_workers, solve_tiles

    tiles = [
        generate(C.FAMILIES[k % len(C.FAMILIES)], k // len(C.FAMILIES), resolution=cfg.resolution)
        for k in range(cfg.tiles)
    ]
    rows = []
    for name in cfg.backends:
        be = get_backend(name)
        device = cfg.device if be.accepts_torch else None
        with finite_checks(False):
            solve_tiles(tiles[:1], backend=be, device=device, workers=1)  # compile the backend's kernels
        for w in cfg.workers:
            n = w if w > 0 else per_core_workers(cfg.tiles)
            progress.set_description(f"tiles {name} workers={n}")

            def solve():
                with finite_checks(False):
                    solve_tiles(tiles, backend=be, device=device, workers=n)  # noqa: B023

            tm = measure(solve, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
            rows.append(
                {
                    "backend": name,
                    "tiles": cfg.tiles,
                    "H": tiles[0].shape[0],
                    "W": tiles[0].shape[1],
                    "workers": n,
                    "s": tm.median_ms / 1e3,
                    "tiles_per_s": cfg.tiles / tm.median_ms * 1e3,
                }
            )
            progress.update(1)
    return rows


def _belief_step(be, states, agent_xy, points, point_mask, goal_points, goal_mask, yaw, foot_z) -> None:
    """One control step of both belief scales: update, then view."""
    for s in states:
        be.belief_update(
            s,
            agent_xy=agent_xy,
            points=points,
            point_mask=point_mask,
            goal_points=goal_points,
            goal_mask=goal_mask,
        )
        be.belief_view(s, agent_xy=agent_xy, yaw=yaw, foot_z=foot_z)


def run_belief(cfg: BeliefBench, progress) -> list[dict]:
    from leap import get_backend
    from leap._arrays import finite_checks

    rng = np.random.default_rng(cfg.seed)
    n, p = cfg.envs, cfg.points
    agent = rng.uniform(2, 14, (n, 2)).astype(np.float32)
    pts = np.concatenate(
        [agent[:, None, :] + rng.uniform(-6, 6, (n, p, 2)), rng.uniform(-0.5, 0.5, (n, p, 1))], -1
    ).astype(np.float32)
    pmask = rng.random((n, p)) < 0.9
    q = min(64, p)  # goal-ray hits: a few rays per step
    gpts = pts[:, :q].copy()
    gmask = rng.random((n, q)) < 0.05
    yaw = rng.uniform(-math.pi, math.pi, n).astype(np.float32)
    foot = np.zeros(n, np.float32)
    rows = []
    for name in cfg.backends:
        progress.set_description(f"belief {name}")
        be = get_backend(name)
        arrs = _backend_inputs(be, cfg.device, agent, pts, pmask, gpts, gmask, yaw, foot)
        a_in, p_in, m_in, g_in, gm_in, y_in, f_in = arrs
        states = [be.belief_init(n, sc, like=a_in) for sc in (C.FINE, C.COARSE)]
        for s in states:
            be.belief_reset(s, m_in[:, 0] | True, a_in)

        step = functools.partial(_belief_step, be, states, a_in, p_in, m_in, g_in, gm_in, y_in, f_in)
        with finite_checks(False):
            tm = measure(step, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
        rows.append(
            {
                "backend": name,
                "envs": n,
                "points": p,
                "ms": tm.median_ms,
                "iqr_ms": tm.spread_ms,
                "env_updates_per_s": n / tm.median_ms * 1e3,
            }
        )
        progress.update(1)
    return rows


def _env_steps(env, gen, count: int) -> None:
    """``count`` environment steps with standard-normal raw actions."""
    import torch

    for _ in range(count):
        env.step(torch.randn((env.num_envs, env.action_dim), generator=gen, device=env.device))


def run_env(cfg: EnvBench, progress) -> list[dict]:
    import torch

    from leap.camera import Intrinsics
    from leap.learn.env import NavEnv, TilePool, default_config
    from leap.terrain.cache import load_or_solve

    rows = []
    for name in cfg.backends:
        progress.set_description(f"env {name}")
        tiles = [
            load_or_solve(f, 0, resolution=cfg.resolution, backend=name, device=cfg.device)
            for f in cfg.families
        ]
        pool = TilePool.from_tiles(tiles, backend=name, device=cfg.device)
        env_cfg = default_config(num_envs=cfg.envs, camera=Intrinsics(width=cfg.width, height=cfg.height))
        env = NavEnv(env_cfg, pool, device=cfg.device, seed=cfg.seed)
        env.reset()
        gen = torch.Generator(device=env.device).manual_seed(cfg.seed)

        steps = functools.partial(_env_steps, env, gen, cfg.steps)
        tm = measure(steps, device=cfg.device, warmup=1, repeats=cfg.repeats)
        rows.append(
            {
                "backend": name,
                "envs": cfg.envs,
                "pixels": cfg.width * cfg.height,
                "ms_per_step": tm.median_ms / cfg.steps,
                "env_steps_per_s": cfg.envs * cfg.steps / tm.median_ms * 1e3,
            }
        )
        progress.update(1)
    return rows


def run_train(cfg: TrainBench, progress) -> list[dict]:
    """``warmup + repeats`` iterations of :func:`leap.learn.train.train` per (backend, variant) in a
    scratch log directory; per-iteration wall times from ``train``'s own clock (both phases end in a
    host read-back, so the device work is included); the median and IQR of the timed iterations."""
    import torch

    from leap.learn.config import PRESETS
    from leap.learn.train import train

    if cfg.envs < 1:
        raise ValueError(f"envs must be ≥ 1, got {cfg.envs}")
    if cfg.tile_seeds < 1:
        raise ValueError(f"tile_seeds must be ≥ 1, got {cfg.tile_seeds}")
    if cfg.repeats < 1 or cfg.warmup < 0:
        raise ValueError(f"repeats must be ≥ 1 and warmup ≥ 0, got {cfg.repeats} and {cfg.warmup}")
    rows = []
    for name in cfg.backends:
        for variant in cfg.variants:
            progress.set_description(f"train {name} {variant}")
            base = PRESETS[cfg.preset](variant)
            iterations = cfg.warmup + cfg.repeats
            samples = base.rollout * cfg.envs
            with tempfile.TemporaryDirectory(prefix="leap-bench-train-") as tmp:
                tcfg = dataclasses.replace(
                    base,
                    backend=name,
                    device=cfg.device,
                    num_envs=cfg.envs,
                    env=dataclasses.replace(base.env, num_envs=cfg.envs),
                    total_steps=iterations * samples,
                    minibatches=min(base.minibatches, samples),
                    tile_seeds=base.tile_seeds[: cfg.tile_seeds],
                    seed=cfg.seed,
                    bf16=base.bf16 and not cfg.device.startswith("cpu"),
                    compile=cfg.compile,
                    checkpoint_every=10**9,  # one checkpoint, at the end
                    stop_after=iterations,
                    log_dir=tmp,
                    progress=False,
                )
                stats: list[dict[str, float]] = []
                train(tcfg, on_iteration=lambda _i, st, out=stats: out.append(st))
            timed = stats[cfg.warmup :]
            it_s = np.array([samples / st["steps_per_s"] for st in timed])
            q25, q50, q75 = np.percentile(it_s, [25, 50, 75])
            rows.append(
                {
                    "backend": name,
                    "variant": variant,
                    "preset": cfg.preset,
                    "envs": cfg.envs,
                    "rollout": base.rollout,
                    "bf16": tcfg.bf16,
                    "compile": cfg.compile,
                    "s_per_iteration": float(q50),
                    "s_per_iteration_iqr": float(q75 - q25),
                    "rollout_s": float(np.median([st["rollout_s"] for st in timed])),
                    "update_s": float(np.median([st["update_s"] for st in timed])),
                    "train_steps_per_s": float(samples / q50),
                    "torch_threads": torch.get_num_threads(),
                }
            )
            progress.update(1)
    return rows


# ---------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _table(rows: list[dict], keys: list[str], headers: list[str] | None = None) -> list[str]:
    headers = headers or keys
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
    return lines


def _markdown(kind: str, rows: list[dict]) -> str:
    """A table for people; the JSON keeps every field."""
    if not rows:
        return f"### {kind}\n\n(no rows)\n"
    lines = [f"### {kind}", ""]
    if kind == "raycast":
        backends = [k[: -len("_grays_per_s")] for k in rows[0] if k.endswith("_grays_per_s")]
        bases = [k[4:-3] for k in rows[0] if k.startswith("bvh_") and k.endswith("_ms") and "_iqr" not in k]
        keys = ["family", "rays"] + [f"{b}_ms" for b in backends] + [f"bvh_{b}_ms" for b in bases]
        keys += [f"speedup_{a}_vs_{b}" for a in backends for b in bases]
        heads = ["family", "rays"] + [f"{b} [ms]" for b in backends] + [f"BVH {b} [ms]" for b in bases]
        heads += [f"{a} vs BVH {b} [×]" for a in backends for b in bases]
        if "column_agreement" in rows[0]:
            keys.append("column_agreement")
            heads.append("depth agreement with column BVH")
        if "mjwarp_heightfield_agreement" in rows[0]:
            keys.append("mjwarp_heightfield_agreement")
            heads.append("mjwarp agreement with heightfield BVH")
        lines += _table(rows, keys, heads)
        lines.append("")
        for a in backends:
            for b in bases:
                vals = np.array([r[f"speedup_{a}_vs_{b}"] for r in rows])
                lines.append(
                    f"- {a} vs BVH {b}: {vals.mean():.2f} ± {vals.std():.2f}× (mean ± std over families)"
                )
    else:
        keys = list(rows[0])
        for r in rows[1:]:
            keys += [k for k in r if k not in keys]
        lines += _table(rows, keys)
    return "\n".join(lines) + "\n"


_RUNNERS = {
    "raycast": run_raycast,
    "eikonal": run_eikonal,
    "tiles": run_tiles,
    "belief": run_belief,
    "env": run_env,
    "train": run_train,
}


def _cases(kind: str, cfg) -> int:
    if kind == "raycast":
        return len(cfg.families) * (len(cfg.backends) + len(cfg.baselines))
    if kind == "train":
        return len(cfg.backends) * len(cfg.variants)
    if kind == "tiles":
        return len(cfg.backends) * len(cfg.workers)
    return len(cfg.backends)


def run(kind: str, cfg: Common) -> dict:
    """Run one sub-benchmark; return {'benchmark', 'config', 'machine', 'rows'} and print the table."""
    from tqdm import tqdm

    with tqdm(total=_cases(kind, cfg), file=sys.stderr, leave=False) as progress:
        rows = _RUNNERS[kind](cfg, progress)
    result = {
        "benchmark": kind,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(cfg).items()},
        "machine": machine_info(cfg.device),
        "rows": rows,
    }
    md = _markdown(kind, rows)
    print(f"machine: {json.dumps(result['machine'])}")
    print(md)
    if cfg.json is not None:
        write_text_atomic(cfg.json, json.dumps(result, indent=2, default=str))
    if cfg.markdown is not None:
        write_text_atomic(cfg.markdown, md)
    return result


PROG = "leap-bench"
WARP_BASELINES = ("column", "heightfield", "mjwarp")
"""Raycast baselines that run on Warp (the mesh BVHs, MuJoCo Warp)."""


def check_invocation(kind: str, cfg: Common, argv: list[str] | None = None) -> Common:
    """``cfg`` checked before anything is built, or ``CLIError`` naming the flag and the fix.

    The device must exist and the JSON/Markdown files be writable. Backends that are not installed are
    skipped with a note when they are the default ``--backends`` (an error if none is left), an error
    when named; likewise the raycast baselines, which run on warp."""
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
    if kind == "raycast":
        explicit_b = cc.flag_given(argv, "--baselines")
        bases = []
        for b in cfg.baselines:
            # (mujoco_warp itself, for 'mjwarp', is checked by run_raycast with its own message.)
            if b in WARP_BASELINES and not cc.installed("warp"):
                extra = "mujoco-warp" if b == "mjwarp" else "warp"
                msg = f"the {b!r} baseline needs the warp package, which is not installed"
                if explicit_b:
                    raise cc.CLIError(
                        f"--baselines {b}: {msg}; install leap-nav[{extra}] or drop it from --baselines"
                    )
                cc.note(prog, f"skipping {msg} (install leap-nav[{extra}] to measure it)")
                continue
            bases.append(b)
        cfg = dataclasses.replace(cfg, baselines=tuple(bases))
    return cfg


def main(argv: list[str] | None = None) -> None:
    import tyro

    from leap.terrain.solve import enable_solve_workers

    enable_solve_workers()

    kinds = {
        "raycast": RaycastBench,
        "eikonal": EikonalBench,
        "tiles": TilesBench,
        "belief": BeliefBench,
        "env": EnvBench,
        "train": TrainBench,
    }
    cfg = tyro.extras.subcommand_cli_from_dict(
        kinds, args=argv, prog=PROG, description=__doc__.split("\n\n")[0]
    )
    kind = next(k for k, v in kinds.items() if type(cfg) is v)
    cfg = cc.report(f"{PROG} {kind}", lambda: check_invocation(kind, cfg, argv))
    run(kind, cfg)


if __name__ == "__main__":
    main()
