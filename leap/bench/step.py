"""``leap-bench step``: NavEnv steps/s on synthetic full-size tiles, or (``--count``) the torch ops and
host synchronisations of one step by part.

The tiles are synthetic full-size (16 m × 10 m at 0.025 m) pillar fields, so the measurement needs
no terrain cache; their φ is the straight-line distance to the goal on feasible cells — a
stand-in with the right dtype, shape and +inf pattern (the step's cost does not depend on φ's
values). The environment is :func:`leap.learn.env.cpu_test_config` at the given size; steps/s are
environment steps/s (N × control steps / s).

The counting (:func:`count_ops`, :func:`count_step_ops`, :class:`StepOps`) is a library too: the step-cost
tests use it.
"""

from __future__ import annotations

import functools
import os
import sys
from collections import Counter
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from leap import constants as C
from leap.bench.common import Common, NoProgress, table
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure

if TYPE_CHECKING:
    import torch

    from leap.learn.env.env import NavEnv

__all__ = [
    "CONFIG",
    "SYNC_OPS",
    "StepBench",
    "StepOps",
    "count_ops",
    "count_step_ops",
    "markdown",
    "progress_total",
    "run",
    "synthetic_tile",
]


@dataclass(frozen=True, kw_only=True)
class StepBench(Common):
    """NavEnv steps on synthetic tiles (no tile solve), or the torch ops and host syncs of one step."""

    backends: tuple[str, ...] = ("numpy",)
    """Backends to measure (any registered name)."""
    envs: tuple[int, ...] = (16,)
    """Environment counts (one row each)."""
    steps: int = 20
    """Control steps per timed call."""
    width: int = 40
    """Image width [px]."""
    height: int = 24
    """Image height [px]."""
    tiles: int = 2
    """Synthetic tiles in the pool."""
    threads: int = 0
    """torch intra-op threads (0: leave torch's setting)."""
    count: bool = False
    """Instead of timing: count the torch ops and host syncs of one step, and of one step where every
    episode ends (after 3 warm-up steps; the counts do not depend on the number of envs or the image)."""


def synthetic_tile(seed: int, *, resolution: float = C.TILE_RESOLUTION) -> SimpleNamespace:
    """A solved-tile look-alike: flat ground with 40 random 0.4 m × 0.4 m × 1 m pillars."""
    from leap.terrain.cost import feasible_mask

    rng = np.random.default_rng(seed)
    w, h = round(C.TILE_SIZE_X / resolution), round(C.TILE_SIZE_Y / resolution)
    heights = rng.uniform(0.0, 0.02, (h, w)).astype(np.float32)
    xs, ys = (np.arange(n) * resolution + resolution / 2 for n in (w, h))
    for cx, cy in rng.uniform((3.0, 1.0), (13.0, 9.0), (40, 2)):
        m = (abs(xs[None, :] - cx) < 0.2) & (abs(ys[:, None] - cy) < 0.2)
        heights[m] = 1.0
    feasible = feasible_mask(heights, resolution=resolution)
    goal, start = np.array([15.0, 5.0]), np.array([1.0, 5.0])
    dist = np.hypot(xs[None, :] - goal[0], ys[:, None] - goal[1]).astype(np.float32)
    phi = np.where(feasible, dist, np.inf).astype(np.float32)
    pts = np.linspace(start, goal, 141).astype(np.float32)
    arc = np.linspace(0.0, 14.0, 141).astype(np.float32)
    tile = SimpleNamespace(family="pillars", seed=seed, resolution=resolution, heights=heights, goal_xy=goal)
    return SimpleNamespace(
        tile=tile,
        feasible=feasible,
        phi=phi,
        chain=SimpleNamespace(points=pts, arclength=arc),
        phi_spawn=float(np.hypot(*(start - goal))),
    )


# -- op and host-sync counting ------------------------------------------------------------------
SYNC_OPS = frozenset({"aten._local_scalar_dense", "aten.nonzero", "aten.masked_select", "aten.lift_fresh"})
"""Aten ops that block the host on a GPU: a scalar read (``.item()``, ``bool(t)``, ``int(t)``,
``.tolist()``), an output whose size depends on the data (``nonzero``, boolean masks), and a
tensor built from Python data (``torch.tensor``, ``new_tensor``: a pageable host-to-device copy
with ``non_blocking=False`` synchronises the stream; a 0-dim Python scalar is exempt, it becomes
a fill). Boolean-mask indexing (``x[mask]``, ``x[mask] = v``) is counted too (:func:`count_ops`)."""

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # .../leap
_HARNESS = os.path.join(_ROOT, "bench") + os.sep

# (module file, function) → part. Files not listed fall back to their module name; ``tiles``
# lookups are charged to their caller.
_PARTS = {
    ("learn/env/camera.py", "integrate_gimbal"): "gimbal",
    ("learn/env/camera.py", "gimbal_rotation"): "camera pose",
    ("learn/env/camera.py", "camera_pose"): "camera pose",
    ("learn/env/camera.py", "optical_axis"): "observations",
    ("learn/env/camera.py", "render"): "render (noise, points)",
    ("learn/env/camera.py", "sphere_entry"): "render (noise, points)",
    ("learn/env/env.py", "_range_noise"): "render (noise, points)",  # the render's noise, drawn first
    ("learn/env/camera.py", "raycast"): "raycast (backend)",
    ("learn/env/env.py", "_goals"): "goal marker",
    ("learn/env/env.py", "_observe"): "observations",
    ("learn/env/env.py", "_belief_view"): "belief view",
    ("learn/env/env.py", "_belief_subset"): "belief update",
    ("learn/env/env.py", "_sense"): "belief update",
    ("learn/env/gaze.py", None): "gimbal",
    ("learn/env/dynamics.py", None): "dynamics",
    ("learn/env/observations.py", None): "observations",
    ("learn/env/reward.py", None): "reward",
    ("learn/env/curriculum.py", None): "curriculum",
}
_API_PARTS = {"raycast": "raycast (backend)", "belief_view": "belief view"}
_RESET_FUNCS = frozenset({"_start_episodes", "_reset_done"})
_SUBSET_FUNCS = frozenset({"_sense", "_observe", "_goals", "_belief_subset"})  # idx = None: all envs


def _part_of(frame) -> tuple[str, bool]:
    """(part, in a reset) of the op being dispatched, from the Python stack."""
    part, reset = None, False
    while frame is not None:
        path = frame.f_code.co_filename
        if path.startswith(_ROOT):
            rel = os.path.relpath(path, _ROOT).replace(os.sep, "/")
            fn = frame.f_code.co_name
            if fn in _RESET_FUNCS or (fn in _SUBSET_FUNCS and frame.f_locals.get("idx") is not None):
                reset = True
            if part is None:
                if rel.startswith(("api.py", "backends/", "_arrays.py")):
                    # Backend internals are charged to the public op that called them (argument
                    # checks in ``_arrays`` to the env function that validates).
                    part = _API_PARTS.get(fn, "belief update" if fn.startswith("belief_") else None)
                elif rel == "learn/env/tiles.py":
                    pass  # charged to the caller
                elif rel.startswith("bench/"):
                    break  # the benchmark harness itself
                else:
                    part = _PARTS.get((rel, fn)) or _PARTS.get((rel, None))
                    if part is None:
                        part = "env (glue)" if rel == "learn/env/env.py" else rel
        frame = frame.f_back
    return part or "other", reset


@dataclass
class StepOps:
    """Counts of dispatched aten ops (≈ kernel launches on a GPU) and host syncs.

    Attributes:
        ops: Ops that compute (≈ one kernel launch each on a GPU) per (phase, part); phase is
            "step" or "reset" (the in-place episode restarts).
        views: View ops (reshape, slice, expand, ...: no kernel) per (phase, part).
        syncs: Host-synchronising ops per (phase, part) (:data:`SYNC_OPS`, boolean masks).
        sites: Compute ops per "file:function" (only with ``detail``).
        sync_sites: Where each sync happened: "file:line op" → count.
    """

    ops: Counter = field(default_factory=Counter)
    views: Counter = field(default_factory=Counter)
    sites: Counter = field(default_factory=Counter)
    syncs: Counter = field(default_factory=Counter)
    sync_sites: Counter = field(default_factory=Counter)

    @property
    def total_ops(self) -> int:
        return sum(self.ops.values())

    @property
    def total_syncs(self) -> int:
        return sum(self.syncs.values())

    def table(self) -> str:
        """A plain-text table: one line per (phase, part), then the sync sites."""
        lines = [f"{'phase':6} {'part':26} {'ops':>6} {'views':>6} {'syncs':>6}"]
        keys = set(self.ops) | set(self.views)
        for key in sorted(keys, key=lambda k: (k[0] != "step", -self.ops[k], k[1])):
            lines.append(
                f"{key[0]:6} {key[1]:26} {self.ops[key]:6d} {self.views[key]:6d} {self.syncs[key]:6d}"
            )
        total_views = sum(self.views.values())
        lines.append(f"{'total':33} {self.total_ops:6d} {total_views:6d} {self.total_syncs:6d}")
        lines += [f"  sync: {site} ×{n}" for site, n in sorted(self.sync_sites.items())]
        return "\n".join(lines)


def _torch():
    import torch

    return torch


def _is_sync(base: str, name: str, args) -> bool:
    """Whether an op blocks the host on a GPU (see :data:`SYNC_OPS`)."""
    if base == "aten.lift_fresh":  # a 0-dim Python scalar (``t[i] = 1.0``) becomes a fill, no copy
        return args[0].dim() > 0
    if base in SYNC_OPS:
        return True
    if name.startswith(("aten.index.", "aten.index_put")):  # x[mask], x[mask] = v
        indices = args[1] if len(args) > 1 else ()
        return any(getattr(i, "dtype", None) == _torch().bool for i in indices if i is not None)
    return False


def _is_view(func) -> bool:
    """Whether an aten op only makes a view (aliases its input, launches no kernel)."""
    returns = func._schema.returns
    return bool(returns) and all(r.alias_info is not None and not r.alias_info.is_write for r in returns)


def count_ops(fn, *args, detail: bool = False, **kwargs) -> tuple[Any, StepOps]:
    """Run ``fn(*args, **kwargs)`` and count every aten op it dispatches, by part.

    Device-independent: the same ops launch the same kernels on a GPU (each ~5–10 µs of launch
    overhead at small sizes) and the same syncs block the host there. Backend kernels (Warp,
    Taichi) and NumPy work are not torch ops and are not counted.

    Returns:
        ``(fn's result, StepOps)``.
    """
    from torch.utils._python_dispatch import TorchDispatchMode

    counts = StepOps()

    class _Counter(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name, base = str(func), str(func.overloadpacket)  # "aten.add.Tensor", "aten.add"
            part, reset = _part_of(sys._getframe(1))
            key = ("reset" if reset else "step", part)
            if _is_sync(base, name, args):
                counts.syncs[key] += 1
                site = _caller_site(sys._getframe(1))
                counts.sync_sites[f"{site} {base}"] += 1
            if _is_view(func):
                counts.views[key] += 1
            else:
                counts.ops[key] += 1
                if detail:
                    counts.sites[_caller_site(sys._getframe(1), function=True)] += 1
            return func(*args, **(kwargs or {}))

    with _Counter():
        out = fn(*args, **kwargs)
    return out, counts


def _caller_site(frame, *, function: bool = False) -> str:
    """file:line (or file:function) of the innermost frame in the leap package."""
    while frame is not None:
        path = frame.f_code.co_filename
        if path.startswith(_ROOT) and not path.startswith(_HARNESS):
            where = frame.f_code.co_name if function else frame.f_lineno
            return f"{os.path.relpath(path, _ROOT)}:{where}"
        frame = frame.f_back
    return "?"


def count_step_ops(env: NavEnv, actions: torch.Tensor, *, detail: bool = False) -> tuple[tuple, StepOps]:
    """Count the ops and host syncs of one ``env.step(actions)`` (see :func:`count_ops`)."""
    return count_ops(env.step, actions, detail=detail)


def _bench_env(backend, num_envs, width, height, device, tiles, seed):
    """A NavEnv on synthetic tiles, reset."""
    from leap.camera import Intrinsics
    from leap.learn.env.config import cpu_test_config
    from leap.learn.env.env import NavEnv
    from leap.learn.env.tiles import TilePool

    pool = TilePool.from_tiles(
        [synthetic_tile(seed + k) for k in range(tiles)], backend=backend, device=device
    )
    cfg = cpu_test_config(num_envs=num_envs, camera=Intrinsics(width=width, height=height))
    env = NavEnv(cfg, pool, device=device, seed=seed)
    env.reset()
    return env


def _counts(env, gen) -> tuple[StepOps, StepOps]:
    """Ops of one step (episodes end as they come) and of one step where every episode ends (budgets
    cut to that step), after 3 warm-up steps."""
    import torch

    n = env.num_envs
    for _ in range(3):
        env.step(torch.randn(n, 4, generator=gen, device=env.device))
    _, plain = count_step_ops(env, torch.randn(n, 4, generator=gen, device=env.device))
    env.budget = env.t + 1
    _, resets = count_step_ops(env, torch.randn(n, 4, generator=gen, device=env.device))
    return plain, resets


def run(cfg: StepBench, progress=None) -> list[dict]:
    """A row per (backend, envs): steps/s, or with ``count`` the op and sync totals and their tables."""
    import torch

    from leap.bench.env import random_steps

    progress = NoProgress() if progress is None else progress
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    rows = []
    for name in cfg.backends:
        for n in cfg.envs:
            progress.set_description(f"step {name} envs={n}")
            env = _bench_env(name, n, cfg.width, cfg.height, cfg.device, cfg.tiles, cfg.seed)
            gen = torch.Generator(device=env.device).manual_seed(cfg.seed)
            row: dict = {"backend": name, "envs": n, "width": cfg.width, "height": cfg.height}
            if cfg.count:
                plain, resets = _counts(env, gen)
                row |= {
                    "ops": plain.total_ops,
                    "syncs": plain.total_syncs,
                    "all_reset_ops": resets.total_ops,
                    "all_reset_syncs": resets.total_syncs,
                    "report": f"-- a step\n{plain.table()}\n-- a step where every episode ends\n{resets.table()}",
                }
            else:
                steps = functools.partial(random_steps, env, gen, cfg.steps)
                tm = measure(steps, device=cfg.device, warmup=cfg.warmup, repeats=cfg.repeats)
                sps = n * cfg.steps / tm.median_ms * 1e3
                row |= {
                    "threads": torch.get_num_threads(),
                    "ms_per_step": tm.median_ms / cfg.steps,
                    "env_steps_per_s": sps,
                    "control_steps_per_s": sps / n,
                }
            rows.append(row)
            progress.update(1)
    return rows


def progress_total(cfg: StepBench) -> int:
    return len(cfg.backends) * len(cfg.envs)


def _body(rows: list[dict]) -> list[str]:
    keys = [k for k in rows[0] if k != "report"]
    lines = table(rows, keys)
    for r in rows:
        if "report" in r:
            lines += [
                "",
                f"{r['backend']}, {r['envs']} envs, {r['width']} × {r['height']}:",
                "```",
                r["report"],
                "```",
            ]
    return lines


def markdown(rows: list[dict]) -> str:
    """The rows' table; with ``--count`` each row's op tables below it."""
    return _markdown("step", rows, _body)


CONFIG = StepBench
"""This case's options (the ``leap-bench step`` flags)."""
