"""``leap-bench raycast``: depth passes of leap's backends against the Warp mesh-BVH baselines.

Per terrain family: ms per full depth pass, rays/s, and the ratio to the Warp mesh-BVH baselines (the
exact column mesh, and IsaacLab's heightfield triangulation) and, with ``--baselines … mjwarp``, to
MuJoCo Warp's ``rays`` on the same tiles as hfields, with ray-by-ray agreement checks (column-mesh
baseline vs our depths, mjwarp vs the heightfield mesh).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np

from leap import cli_checks as cc
from leap import constants as C
from leap.bench.common import Common, NoProgress, backend_inputs, table, torch_inputs
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure

WARP_BASELINES = ("column", "heightfield", "mjwarp")
"""Raycast baselines that run on Warp (the mesh BVHs, MuJoCo Warp)."""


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


def _time_into(row: dict, prefix: str, call, cfg: RaycastBench):
    """Time ``call``; put its median and IQR into ``row`` as ``<prefix>_ms``, ``<prefix>_iqr_ms``."""
    tm = measure(call, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
    row[f"{prefix}_ms"] = tm.median_ms
    row[f"{prefix}_iqr_ms"] = tm.spread_ms
    return tm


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
    inputs = torch_inputs(cfg.device, tile, origins, rot, dirs)
    return ms, inputs, baseline.bvh_raycast(ms, *inputs, max_range=C.CAMERA_MAX_RANGE)


def _measure_mjwarp(cfg: RaycastBench, row: dict, heights, tile, origins, rot, dirs, wp_device: str):
    """Time mujoco_warp's full depth pass and its ``rays`` launch alone; return the ranges."""
    import warp as wp

    from leap.bench import mjwarp

    ms = mjwarp.build_mjwarp_scene(
        heights, cfg.resolution, num_envs=len(origins), num_rays=len(dirs), device=wp_device
    )
    t_in, o_in, r_in, d_in = torch_inputs(cfg.device, tile, origins, rot, dirs)
    out = mjwarp.mjwarp_raycast(ms, t_in, o_in, r_in, d_in, max_range=C.CAMERA_MAX_RANGE)
    call = functools.partial(
        mjwarp.mjwarp_raycast, ms, t_in, o_in, r_in, d_in, max_range=C.CAMERA_MAX_RANGE, out=out
    )
    _time_into(row, "bvh_mjwarp", call, cfg)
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


def run(cfg: RaycastBench, progress=None) -> list[dict]:
    """One row per family: every backend's and baseline's depth pass, speed-ups, agreement."""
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
    progress = NoProgress() if progress is None else progress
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
            h_in, t_in, o_in, r_in, d_in, g_in = backend_inputs(
                be, cfg.device, heights, tile, origins, rot, dirs, goals
            )
            scene = be.scene(h_in, resolution=cfg.resolution)
            out = be.raycast(scene, t_in, o_in, r_in, d_in, g_in, max_range=C.CAMERA_MAX_RANGE)
            with finite_checks(False):
                call = functools.partial(
                    be.raycast, scene, t_in, o_in, r_in, d_in, g_in, max_range=C.CAMERA_MAX_RANGE, out=out
                )
                tm = _time_into(row, name, call, cfg)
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
            _time_into(row, f"bvh_{kind}", call, cfg)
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


def progress_total(cfg: RaycastBench) -> int:
    return len(cfg.families) * (len(cfg.backends) + len(cfg.baselines))


def check(cfg: RaycastBench, argv: list[str] | None, prog: str) -> RaycastBench:
    """The baselines that run on Warp: skipped with a note when they are the default ``--baselines``
    and warp is not installed, an error when named."""
    explicit = cc.flag_given(argv, "--baselines")
    bases = []
    for b in cfg.baselines:
        # (mujoco_warp itself, for 'mjwarp', is checked by run with its own message.)
        if b in WARP_BASELINES and not cc.installed("warp"):
            extra = "mujoco-warp" if b == "mjwarp" else "warp"
            msg = f"the {b!r} baseline needs the warp package, which is not installed"
            if explicit:
                raise cc.CLIError(
                    f"--baselines {b}: {msg}; install leap-nav[{extra}] or drop it from --baselines"
                )
            cc.note(prog, f"skipping {msg} (install leap-nav[{extra}] to measure it)")
            continue
        bases.append(b)
    return dataclasses.replace(cfg, baselines=tuple(bases))


def _body(rows: list[dict]) -> list[str]:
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
    lines = table(rows, keys, heads)
    lines.append("")
    for a in backends:
        for b in bases:
            vals = np.array([r[f"speedup_{a}_vs_{b}"] for r in rows])
            lines.append(
                f"- {a} vs BVH {b}: {vals.mean():.2f} ± {vals.std():.2f}× (mean ± std over families)"
            )
    return lines


def markdown(rows: list[dict]) -> str:
    """Per family: each backend's and baseline's ms, the speed-ups, the agreements; then mean ± std."""
    return _markdown("raycast", rows, _body)


CONFIG = RaycastBench
"""This case's options (the ``leap-bench raycast`` flags)."""
