"""Figures of solved tiles in the style of the paper's Figs. 3–4.

Each panel shows the heightmap, the infeasible region (§3: untraversable cores in black, the
0.15 m footprint dilation band lighter), contours of the normalised cost-to-go φ/φ(x0*) (§4),
the waypoint chain in yellow with its nodes at difficulty d = 0, 0.1, …, 1 (§5), the spawn x0*
(cyan circle, with the heading hint) and the goal (green star). Features that a level gaze from
the spawn cannot see (the family's ``hidden`` features) are outlined in red.

Matplotlib is driven through :class:`matplotlib.figure.Figure` (no pyplot state), and PNGs are
written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from leap import constants as C
from leap._io import atomic_output
from leap.terrain import cost as cost_mod
from leap.terrain.families import FAMILY_SPECS
from leap.terrain.primitives import Disk, Rect
from leap.terrain.tile import SolvedTile

__all__ = ["draw_solved", "save_family_figure", "save_overview"]

PHI_LEVELS = np.round(np.arange(0.1, 1.51, 0.1), 2)
"""Contour levels of φ/φ(x0*)."""

_INFEASIBLE = ListedColormap([(0, 0, 0, 0), (0.35, 0.35, 0.38, 0.75), (0.0, 0.0, 0.0, 0.95)])
"""0: feasible (transparent), 1: dilation band (grey), 2: untraversable core (black)."""


def _outline(ax: Axes, shape: Rect | Disk, **kw) -> None:
    if isinstance(shape, Rect):
        c, s = math.cos(shape.angle), math.sin(shape.angle)
        hl, hw = 0.5 * shape.length, 0.5 * shape.width
        corners = [
            (shape.cx + c * u - s * v, shape.cy + s * u + c * v)
            for u, v in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))
        ]
        ax.add_patch(Polygon(corners, closed=True, fill=False, **kw))
    else:
        ax.add_patch(Circle((shape.cx, shape.cy), shape.radius, fill=False, **kw))


def draw_solved(ax: Axes, solved: SolvedTile, *, title: str | None = None, colorbar: bool = False) -> None:
    """Draw one solved tile onto ``ax`` (heights, infeasible region, φ contours, chain, spawn, goal)."""
    t = solved.tile
    ex, ey = t.extent
    extent = (0.0, ex, 0.0, ey)
    h = t.heights
    lo, hi = np.percentile(h, [1, 99.5])
    img = ax.imshow(
        h,
        origin="lower",
        extent=extent,
        cmap="gist_earth",
        vmin=lo - 0.3,
        vmax=hi + 0.2,
        interpolation="nearest",
    )
    core = cost_mod.untraversable(h, dh_max=C.DH_MAX)
    layer = np.where(core, 2, np.where(solved.feasible, 0, 1))
    ax.imshow(layer, origin="lower", extent=extent, cmap=_INFEASIBLE, vmin=0, vmax=2, interpolation="nearest")
    norm = np.where(np.isfinite(solved.phi), solved.phi / solved.phi_spawn, np.nan)
    xs = (np.arange(t.shape[1]) + 0.5) * t.resolution
    ys = (np.arange(t.shape[0]) + 0.5) * t.resolution
    cs = ax.contour(xs, ys, norm, levels=PHI_LEVELS, cmap="plasma", linewidths=1.0, vmin=0, vmax=1.5)
    for name in FAMILY_SPECS[t.family].hidden:
        for s in t.feature_shapes(name):
            _outline(ax, s, edgecolor="red", linewidth=1.0, linestyle="--")
    p = solved.chain.points
    ax.plot(p[:, 0], p[:, 1], color="yellow", linewidth=1.8, solid_capstyle="round")
    nodes = solved.chain.at_difficulty(np.linspace(0.0, 1.0, 11))
    ax.plot(
        nodes[:, 0],
        nodes[:, 1],
        "o",
        color="yellow",
        markersize=3.5,
        markeredgecolor="k",
        markeredgewidth=0.5,
    )
    sx, sy = t.spawn_xy
    ax.plot([sx], [sy], "o", markersize=9, markerfacecolor="none", markeredgecolor="cyan", markeredgewidth=2)
    ax.annotate(
        "",
        xy=(sx + 0.9 * math.cos(t.spawn_yaw), sy + 0.9 * math.sin(t.spawn_yaw)),
        xytext=(sx, sy),
        arrowprops={"arrowstyle": "->", "color": "cyan", "lw": 1.2},
    )
    gx, gy = t.goal_xy
    ax.plot([gx], [gy], "*", markersize=15, color="lime", markeredgecolor="k", markeredgewidth=0.6)
    ax.set_xlim(0, ex)
    ax.set_ylim(0, ey)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        title if title is not None else f"{t.family} · seed {t.seed} · φ(x0*) = {solved.phi_spawn:.1f} m",
        fontsize=9,
        family="monospace",
    )
    if colorbar:
        fig = ax.figure
        fig.colorbar(img, ax=ax, location="right", fraction=0.035, pad=0.02, label="height [m]")
        fig.colorbar(cs, ax=ax, location="bottom", fraction=0.05, pad=0.12, aspect=40, label="φ / φ(x0*)")


def _legend(ax: Axes) -> None:
    handles = [
        Line2D([], [], color="k", linewidth=6, label="untraversable (Δh > 0.4 m)"),
        Line2D(
            [], [], color=(0.35, 0.35, 0.38), linewidth=6, alpha=0.75, label="footprint dilation (0.15 m)"
        ),
        Line2D([], [], color="yellow", marker="o", markeredgecolor="k", label="waypoint chain, d = 0…1"),
        Line2D([], [], color="cyan", marker="o", markerfacecolor="none", linestyle="none", label="spawn x0*"),
        Line2D(
            [],
            [],
            color="lime",
            marker="*",
            markersize=12,
            markeredgecolor="k",
            linestyle="none",
            label="goal",
        ),
        Line2D([], [], color="red", linestyle="--", label="hidden from a level gaze"),
        Line2D([], [], color="purple", label="φ/φ(x0*) contours, 0.1 apart"),
    ]
    ax.legend(handles=handles, loc="center", frameon=False, fontsize=8)
    ax.axis("off")


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    with atomic_output(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return path


def save_family_figure(solved: SolvedTile, path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Write one tile's figure to ``path`` (PNG)."""
    fig = Figure(figsize=(9.5, 5.2))
    ax = fig.add_subplot()
    draw_solved(ax, solved, colorbar=True)
    return _save(fig, Path(path), dpi)


def save_overview(solved: Sequence[SolvedTile], path: str | os.PathLike, *, dpi: int = 120) -> Path:
    """Write all tiles side by side (3 per row, plus a legend) to ``path`` (PNG)."""
    n = len(solved)
    if n == 0:
        raise ValueError("save_overview needs at least one solved tile")
    cols = min(3, n + 1)
    rows = math.ceil((n + 1) / cols)
    fig = Figure(figsize=(5.2 * cols, 3.5 * rows))
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, s in zip(axes, solved, strict=False):
        draw_solved(ax, s)
    _legend(axes[n])
    for ax in axes[n + 1 :]:
        ax.axis("off")
    fig.suptitle(
        "LEAP terrain families (paper Fig. 4): normalised cost-to-go and waypoint chains", fontsize=11
    )
    return _save(fig, Path(path), dpi)
