"""Animations of episodes: per control step, the top-down map beside the depth image and the fine belief map.

:func:`write_episode_video` takes what a script recorded while stepping a ``NavEnv`` (one
:class:`VideoFrame` per control step, grouped in :class:`VideoEpisode`) and writes one animation:
MP4 when ffmpeg is installed (``matplotlib.animation.FFMpegWriter``), else GIF (``PillowWriter``).
``examples/07_video.py`` shows the recording.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leap import constants as C

BELIEF_TITLES = ("μ̂ [m]", "σ̂ [m]", "n_c", "n_g", "n_v")
"""The five channels of a belief view (§8), in order."""


@dataclass
class VideoFrame:
    """What one control step shows.

    Attributes:
        xy: Body position [m], shape (2,). yaw: body heading [rad]. pan, tilt: gimbal angles [rad].
        depth: z-depth image [m], shape (H, W), NaN or +inf for misses.
        bm_fine: Fine belief view, shape (5, 32, 32) (heading up, §8).
        height: Camera height above the ground below it [m] (for the view cone's footprint).
    """

    xy: np.ndarray
    yaw: float
    pan: float
    tilt: float
    depth: np.ndarray
    bm_fine: np.ndarray
    height: float = C.CAMERA_OFFSET[2] + 0.3


@dataclass
class VideoEpisode:
    """One episode: its tile (``leap.terrain`` Tile: ``heights``, ``extent``, ``goal_xy``), frames, caption."""

    tile: object
    frames: list[VideoFrame] = field(default_factory=list)
    caption: str = ""


def view_cone(f: VideoFrame, hfov: float, vfov: float, max_range: float) -> np.ndarray:
    """Ground footprint (4, 2) of the camera's view: rays at pan ± hfov/2 and tilt ± vfov/2 from a
    camera ``f.height`` above level ground, far edge capped at ``max_range`` (tilt < 0 looks down)."""
    look = f.yaw + f.pan

    def reach(elevation: float) -> float:
        return max_range if elevation >= 0 else min(max_range, f.height / math.tan(-elevation))

    near, far = reach(f.tilt - vfov / 2), reach(f.tilt + vfov / 2)
    angles = (look - hfov / 2, look + hfov / 2)
    ring = [(near, angles[0]), (far, angles[0]), (far, angles[1]), (near, angles[1])]
    return np.array([(f.xy[0] + r * math.cos(a), f.xy[1] + r * math.sin(a)) for r, a in ring])


def write_episode_video(
    episodes: Sequence[VideoEpisode],
    path: str | os.PathLike,
    fps: int = 10,
    *,
    hfov: float = C.CAMERA_HFOV,
    vfov: float = C.CAMERA_VFOV,
    max_range: float = 10.0,
    figsize: tuple[float, float] = (12.0, 4.6),
    dpi: int = 80,
) -> Path:
    """Animate ``episodes`` (one frame per control step) and write the file.

    Returns:
        The path written: ``path`` with suffix ``.mp4`` (ffmpeg available) or ``.gif``.
    """
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Polygon

    steps = [(e, k) for e in episodes for k in range(len(e.frames))]
    if not steps:
        raise ValueError("no frames to animate")
    mp4 = animation.writers.is_available("ffmpeg")
    path = Path(path).with_suffix(".mp4" if mp4 else ".gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    bm = np.stack([f.bm_fine for e, k in steps for f in (e.frames[k],)])  # (T, 5, 32, 32)
    top = np.maximum(np.nanmax(bm, axis=(0, 2, 3)), 1e-3)

    fig = plt.figure(figsize=figsize)
    grid = fig.add_gridspec(2, 7, width_ratios=(1.6, 1.6, 1, 1, 1, 1, 1))
    ax_map, ax_depth = fig.add_subplot(grid[:, :2]), fig.add_subplot(grid[0, 2:5])
    ax_bm = [fig.add_subplot(grid[1, 2 + c]) for c in range(5)]
    ax_text = fig.add_subplot(grid[0, 5:])
    ax_text.axis("off")
    e0, f0 = steps[0][0], steps[0][0].frames[0]
    extent = (0.0, e0.tile.extent[0], 0.0, e0.tile.extent[1])
    terrain = ax_map.imshow(
        e0.tile.heights, origin="lower", extent=extent, cmap="gist_earth", vmin=-1.9, vmax=1.7
    )
    (goal,) = ax_map.plot(*e0.tile.goal_xy, "*", color="lime", mec="k", ms=14)
    (trail,) = ax_map.plot([], [], color="red", lw=1.5)
    (heading,) = ax_map.plot([], [], color="k", lw=2)
    cone = ax_map.add_patch(Polygon(view_cone(f0, hfov, vfov, max_range), fc="cyan", ec="cyan", alpha=0.35))
    ax_map.set_xlim(extent[:2])
    ax_map.set_ylim(extent[2:])
    ax_map.tick_params(labelsize=7)

    def finite(d: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(d), d, np.nan)  # misses drawn blank

    depth = ax_depth.imshow(
        finite(f0.depth), cmap="viridis_r", vmin=0, vmax=max_range, interpolation="nearest"
    )
    ax_depth.set_title(f"depth [m] (0–{max_range:g}; blank: no return)", fontsize=8)
    ax_depth.set_xticks([])
    ax_depth.set_yticks([])
    half = 16 * C.FINE.resolution
    views = []
    for c, ax in enumerate(ax_bm):
        kw = dict(vmin=-1, vmax=1, cmap="coolwarm") if c == 0 else dict(cmap="viridis", vmin=0, vmax=top[c])
        views.append(ax.imshow(f0.bm_fine[c][::-1, ::-1], extent=(half, -half, -half, half), **kw))
        ax.set_title(f"fine {BELIEF_TITLES[c]}", fontsize=8)
        ax.tick_params(labelsize=6)
    text = ax_text.text(0.0, 0.9, "", fontsize=9, va="top", transform=ax_text.transAxes)
    fig.subplots_adjust(left=0.04, right=0.99, bottom=0.06, top=0.93, wspace=0.35, hspace=0.25)

    def draw(i: int):
        e, k = steps[i]
        f = e.frames[k]
        if k == 0:  # a new episode: its tile and goal
            terrain.set_data(e.tile.heights)
            goal.set_data([e.tile.goal_xy[0]], [e.tile.goal_xy[1]])
        trail.set_data(*np.array([g.xy for g in e.frames[: k + 1]]).T)
        heading.set_data(*np.array([f.xy, f.xy + 0.6 * np.array([math.cos(f.yaw), math.sin(f.yaw)])]).T)
        cone.set_xy(view_cone(f, hfov, vfov, max_range))
        depth.set_data(finite(f.depth))
        for c, img in enumerate(views):
            img.set_data(f.bm_fine[c][::-1, ::-1])
        text.set_text(
            f"{e.caption}\nt = {k * C.DT:.1f} s (step {k})\n"
            f"pan {math.degrees(f.pan):+.0f}°, tilt {math.degrees(f.tilt):+.0f}°"
        )
        return [trail, heading, cone, depth, text, *views]

    anim = animation.FuncAnimation(fig, draw, frames=len(steps), blit=False)
    writer = animation.FFMpegWriter(fps=fps) if mp4 else animation.PillowWriter(fps=fps)
    anim.save(path, writer=writer, dpi=dpi)
    plt.close(fig)
    return path
