"""``leap-bench belief``: env-updates/s of the two-scale belief update and views."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from leap import constants as C
from leap.bench.common import Common, NoProgress, backend_inputs
from leap.bench.common import markdown as _markdown
from leap.bench.timing import measure


@dataclass(frozen=True, kw_only=True)
class BeliefBench(Common):
    """Two-scale belief update (scroll, decay, diffusion, scatter) and views."""

    envs: int = 4096
    """Environments."""
    points: int = C.CAMERA_WIDTH * C.CAMERA_HEIGHT
    """Terrain points scattered per environment and step (a full depth image by default)."""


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


def run(cfg: BeliefBench, progress=None) -> list[dict]:
    progress = NoProgress() if progress is None else progress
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
        arrs = backend_inputs(be, cfg.device, agent, pts, pmask, gpts, gmask, yaw, foot)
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


def markdown(rows: list[dict]) -> str:
    """Every field of every row."""
    return _markdown("belief", rows)


CONFIG = BeliefBench
"""This case's options (the ``leap-bench belief`` flags)."""
