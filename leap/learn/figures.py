"""Figures of the evaluation protocols (SPEC §12; paper Figs. 4–6), written as PNGs.

* :func:`plot_robustness` — Fig. 5: success, fall and timeout rate against spawn distance d;
* :func:`plot_gaze` — Fig. 6: dwell-time heatmap of the camera direction per row, one traced
  episode overlaid (the same tile and episode for every row);
* :func:`plot_rollouts` — Fig. 4: one held-out tile per family with trajectories, spawn, goal,
  falls;
* :func:`plot_episode_strip` — frames of one episode: depth image, fine and coarse belief map
  (μ̂ where observed) and the gaze on the heightmap;
* :func:`plot_training_curves` — curriculum difficulty, success, fall rate and return against
  environment steps, one line per run (:func:`read_training_log` reads a ``leap-train`` log dir),
  plus the periodic fixed-d validation (:mod:`leap.learn.curves`), action σ and the timed-out
  step share where the runs logged them.

Matplotlib is used through :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot
state, no display), and every PNG is written atomically (temporary file + ``os.replace``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap, PowerNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from matplotlib.ticker import FormatStrFormatter

from leap import constants as C
from leap._io import atomic_output
from leap.learn.curves import std_error, validation_distances, validation_table

__all__ = [
    "gaze_figure",
    "plot_episode_strip",
    "plot_gaze",
    "plot_robustness",
    "plot_rollouts",
    "plot_training_curves",
    "read_training_log",
    "render_depth",
    "robustness_band_label",
    "robustness_figure",
    "save_png",
]

_RED = ListedColormap(["red"])
_OBSERVED = 0.1
"""Belief cells with a decayed point count n_c below this are drawn blank (unobserved): diffusion
(§8) spreads tiny weights over the whole grid."""
_COLORS = {"passive": "tab:gray", "sweep": "tab:orange", "active": "tab:blue", "gt": "tab:green"}


def _color(name: str, k: int) -> str:
    base = name.split("-", 1)[1] if name.startswith("planner-") else name
    return _COLORS.get(base, f"C{k % 10}")


def save_png(fig: Figure, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Render ``fig`` with Agg and write it to ``path`` atomically; returns the path."""
    path = Path(path)
    FigureCanvasAgg(fig)
    with atomic_output(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return path


# -- Fig. 5 ---------------------------------------------------------------------------------------
def robustness_band_label(counts: Mapping[str, tuple[int, int]] | None) -> str:
    """What the shaded band of :func:`plot_robustness` is, for its title.

    Args:
        counts: ``{row: (seeds k, episodes n per point and seed)}``; None: unknown.
    """
    if not counts:
        return "mean ± std over seeds"
    ks = sorted({int(k) for k, _ in counts.values()})
    ns = sorted({int(n) for _, n in counts.values()})
    n_txt = str(ns[0]) if len(ns) == 1 else f"{ns[0]}–{ns[-1]}"
    one, many = [k for k in ks if k <= 1], [k for k in ks if k > 1]
    parts = []
    if one:
        parts.append(f"success rate, ± 1 s.e. over n = {n_txt} episodes per point")
    if many:
        k_txt = str(many[0]) if len(many) == 1 else f"{many[0]}–{many[-1]}"
        parts.append(f"mean ± std over k = {k_txt} seeds (n = {n_txt} episodes per point and seed)")
    return "; ".join(parts) if len(parts) == 1 else "rows of 1 seed: " + parts[0] + "; others: " + parts[1]


def plot_robustness(
    summary: Mapping[str, Mapping[float, Mapping[str, tuple[float, float]]]],
    path: str | os.PathLike,
    *,
    counts: Mapping[str, tuple[int, int]] | None = None,
) -> Path:
    """Write :func:`robustness_figure` to ``path`` (PNG); returns the path."""
    return save_png(robustness_figure(summary, counts=counts), path)


def robustness_figure(
    summary: Mapping[str, Mapping[float, Mapping[str, tuple[float, float]]]],
    *,
    counts: Mapping[str, tuple[int, int]] | None = None,
) -> Figure:
    """Success / fall / timeout % against spawn distance d, one curve per row, with a band.

    The band of a row evaluated with several seeds is ± the std over its seeds; of a row with one
    seed (whose std over seeds is 0), ± 1 binomial standard error sqrt(p (1 − p) / n) of the rate
    over the n episodes of the point. The title says which, and the legend shows n.

    Args:
        summary: ``{row: {d: {"success"|"fall"|"timeout": (mean %, std %)}}}``
            (``evaluate.summarize_robustness``).
        counts: ``{row: (seeds k, episodes n per point and seed)}``
            (``evaluate.report.robustness_counts``); None: bands are the given std, labelled as
            over seeds.
    """
    if not summary:
        raise ValueError("summary must hold at least one row")
    counts = dict(counts) if counts else None
    fig = Figure(figsize=(12, 3.9), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    for ax, key in zip(axes, ("success", "fall", "timeout"), strict=True):
        for k, (name, per_d) in enumerate(summary.items()):
            ds = sorted(per_d)
            m = np.array([per_d[d][key][0] for d in ds])
            s = np.array([per_d[d][key][1] for d in ds])
            label = name
            if counts is not None and name in counts:
                seeds, n = (int(v) for v in counts[name])
                if seeds <= 1:
                    p = np.clip(m / 100.0, 0.0, 1.0)
                    s = 100.0 * np.array([std_error(float(v), n) for v in p])
                    label = f"{name} (n = {n})"
                else:
                    label = f"{name} ({seeds} seeds × n = {n})"
            c = _color(name, k)
            ls = "--" if name.startswith("planner-") else "-"
            # decreasing widths keep coinciding curves visible (the planner rows share body paths)
            ax.plot(
                ds,
                m,
                ls,
                marker="o",
                ms=3 + 1.5 * (len(summary) - 1 - k),
                lw=1.2 + 1.2 * (len(summary) - 1 - k),
                color=c,
                label=label,
                alpha=0.9,
            )
            if np.isfinite(s).any():
                ax.fill_between(ds, m - s, m + s, color=c, alpha=0.15, lw=0)
        ax.set_title(f"{key} rate", fontsize=10)
        ax.set_xlabel("spawn distance d (fraction of the waypoint chain)")
        ax.set_ylim(-2, 102)
        ax.set_xlim(0, 1.05)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("% of episodes (n per point in the legend)" if counts else "% of episodes")
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(
        f"Robustness to spawn distance (held-out layouts; {robustness_band_label(counts)})", fontsize=10
    )
    return fig


# -- Fig. 6 ---------------------------------------------------------------------------------------
def plot_gaze(
    densities: Mapping[str, np.ndarray], traces: Mapping[str, Any], path: str | os.PathLike
) -> Path:
    """Write :func:`gaze_figure` to ``path`` (PNG); returns the path."""
    return save_png(gaze_figure(densities, traces), path)


def gaze_figure(densities: Mapping[str, np.ndarray], traces: Mapping[str, Any]) -> Figure:
    """Dwell-time heatmaps of the camera direction, one panel per row, with a traced episode.

    Panels run in Table I order (``evaluate.report.row_order``) and share one square-root colour
    scale (one colourbar), so the panels' intensities compare.

    Args:
        densities: ``{row: (TILT_BINS, PAN_BINS) array}`` of dwell-time fractions (unit mass) over
            pan ∈ [−85°, 85°] (columns) and tilt ∈ [−60°, 60°] (rows, bottom = −60°).
        traces: ``{row: EpisodeTrace}`` (its ``pan``, ``tilt`` per step [rad]) overlaid as a line.
    """
    from leap.learn.evaluate.report import row_order

    if not densities:
        raise ValueError("densities must hold at least one row")
    names = row_order(list(densities))
    dens_of = {name: np.asarray(densities[name], np.float64) for name in names}
    n = len(names)
    # wide enough for the title with one panel too (the title names the traced episode)
    fig = Figure(figsize=(max(3.6 * n + 1.2, 7.5), 4.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, sharey=True))
    pan_lim, tilt_lim = math.degrees(C.PAN_LIMIT), math.degrees(C.TILT_LIMIT)
    # One square-root colour scale over all panels: a locked gaze (one bin) keeps the top of the
    # scale and a sweep's spread shows as dimmer bins, comparable panel to panel.
    vmax = max(max(float(d.max()) for d in dens_of.values()), 1e-12)
    norm = PowerNorm(gamma=0.5, vmin=0.0, vmax=vmax)
    im = None
    for ax, name in zip(axes, names, strict=True):
        dens = dens_of[name]
        # Column 0 is pan = −85°; pan > 0 is left (§6), so the x axis runs from +85° (left) to −85°.
        im = ax.imshow(
            dens,
            origin="lower",
            extent=(-pan_lim, pan_lim, -tilt_lim, tilt_lim),
            cmap="magma",
            norm=norm,
            aspect="auto",
            interpolation="nearest",
        )
        tr = traces.get(name)
        if tr is not None and len(tr.pan):
            p, t = np.degrees(np.asarray(tr.pan)), np.degrees(np.asarray(tr.tilt))
            ax.plot(p, t, color="cyan", lw=0.9, alpha=0.9)
            ax.plot(p[:1], t[:1], "o", color="cyan", ms=4)
            ax.plot(p[-1:], t[-1:], "s", color="cyan", ms=4)
        ax.axhline(0, color="w", lw=0.4, alpha=0.5)
        ax.axvline(0, color="w", lw=0.4, alpha=0.5)
        ax.set_xlim(pan_lim, -pan_lim)
        ax.set_title(f"{name}  (mass {dens.sum():.2f})", fontsize=9)
        ax.set_xlabel("pan [deg] (+ = left)")
    axes[0].set_ylabel("tilt [deg] (− = down)")
    # Ticks evenly spaced on the square-root scale (matplotlib's linear ticks crowd at its top end).
    cb = fig.colorbar(
        im,
        ax=list(axes),
        location="bottom",
        shrink=min(0.8, 0.35 + 0.15 * n),
        pad=0.02,
        label="dwell-time fraction per bin (shared scale)",
    )
    cb.set_ticks(norm.vmax * np.linspace(0.0, 1.0, 5) ** 2)
    cb.ax.xaxis.set_major_formatter(FormatStrFormatter("%.2g"))
    shared = next((traces[k] for k in names if traces.get(k) is not None), None)
    shared = shared or next((t for t in traces.values() if t is not None), None)
    where = f"\ntrace: {shared.family} layout {shared.layout}, episode {shared.episode}" if shared else ""
    fig.suptitle(f"Gaze dwell time over held-out episodes{where}", fontsize=10)
    return fig


# -- Fig. 4 ---------------------------------------------------------------------------------------
def _draw_tile(ax, solved, *, chain: bool = True):
    """Draw the tile's heightmap, infeasible cells, chain and goal; returns the heightmap image."""
    t = solved.tile
    ex, ey = t.extent
    h = np.asarray(t.heights)
    lo, hi = np.percentile(h, [1, 99.5])
    height_im = ax.imshow(
        h,
        origin="lower",
        extent=(0, ex, 0, ey),
        cmap="gist_earth",
        vmin=lo - 0.3,
        vmax=hi + 0.2,
        interpolation="nearest",
    )
    infeasible = np.where(np.asarray(solved.feasible), np.nan, 1.0)
    ax.imshow(
        infeasible,
        origin="lower",
        extent=(0, ex, 0, ey),
        cmap="Greys",
        vmin=0,
        vmax=1.4,
        alpha=0.55,
        interpolation="nearest",
    )
    if chain:
        p = np.asarray(solved.chain.points)
        ax.plot(p[:, 0], p[:, 1], color="yellow", lw=1.0, ls=":", alpha=0.9)
    gx, gy = t.goal_xy
    ax.add_patch(Circle((gx, gy), C.GOAL_RADIUS, fill=False, ec="lime", lw=1.5))
    ax.plot([gx], [gy], "*", ms=11, color="lime", mec="k", mew=0.5)
    ax.set_xlim(0, ex)
    ax.set_ylim(0, ey)
    ax.set_aspect("equal")
    return height_im


def plot_rollouts(
    tiles: Mapping[str, Any],
    traces: Mapping[tuple[str, int], Any],
    path: str | os.PathLike,
    *,
    title: str = "",
) -> Path:
    """One held-out tile per family with the traced episodes' trajectories.

    Args:
        tiles: ``{family: SolvedTile}`` (the tile every trace of that family ran on).
        traces: ``{(family, episode): EpisodeTrace}``.
        path: PNG destination.
        title: Row name shown in the title.
    """
    if not tiles:
        raise ValueError("tiles must hold at least one family")
    fams = list(tiles)
    cols = min(3, len(fams))
    rows = math.ceil(len(fams) / cols)
    fig = Figure(figsize=(max(6.5, 5.2 * cols), 3.6 * rows + 0.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    marks = {"success": ("o", "lime"), "fall": ("X", "red"), "timeout": ("s", "orange")}
    for ax, fam in zip(axes[: len(fams)], fams, strict=True):
        st = tiles[fam]
        _draw_tile(ax, st)
        mine = sorted((k[1], tr) for k, tr in traces.items() if k[0] == fam)
        counts = {"success": 0, "fall": 0, "timeout": 0}
        for e, tr in mine:
            xy = np.asarray(tr.xy, np.float64).reshape(-1, 2)
            if tr.end_xy is not None:
                xy = np.vstack([xy, np.asarray(tr.end_xy)[None]])
            c = f"C{e % 10}"
            ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.2)
            ax.plot(xy[:1, 0], xy[:1, 1], "^", color="cyan", mec="k", ms=6)
            m, mc = marks.get(tr.outcome, ("d", "w"))
            ax.plot(xy[-1:, 0], xy[-1:, 1], m, color=mc, mec="k", ms=7 if tr.outcome == "fall" else 5)
            counts[tr.outcome] = counts.get(tr.outcome, 0) + 1
        ax.set_title(
            f"{fam} · seed {st.tile.seed} · {len(mine)} episodes "
            f"({counts['success']} ✓, {counts['fall']} fall, {counts['timeout']} timeout)",
            fontsize=8,
        )
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in axes[len(fams) :]:
        ax.axis("off")
    handles = [
        Line2D([], [], marker="^", color="cyan", mec="k", ls="none", label="spawn"),
        Line2D([], [], marker="*", color="lime", mec="k", ls="none", ms=10, label="goal (r = 0.5 m)"),
        Line2D([], [], marker="o", color="lime", mec="k", ls="none", label="success"),
        Line2D([], [], marker="X", color="red", mec="k", ls="none", label="fall"),
        Line2D([], [], marker="s", color="orange", mec="k", ls="none", label="timeout"),
        Line2D([], [], color="yellow", ls=":", label="waypoint chain (true φ)"),
        Line2D([], [], color="grey", lw=6, alpha=0.6, label="infeasible (§3)"),
    ]
    fig.legend(
        handles=handles, loc="outside lower center", ncol=3 if cols == 1 else 7, frameon=False, fontsize=8
    )
    fig.suptitle(f"Rollouts on held-out layouts — {title}", fontsize=11)
    return save_png(fig, path)


# -- episode strip --------------------------------------------------------------------------------
def render_depth(
    solved,
    camera,
    body_xyz: np.ndarray,
    body_rot: np.ndarray,
    pan: float,
    tilt: float,
    marker_z: float,
    *,
    backend: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (noise-free) z-depth image and goal-bit mask of one pose on one tile (§7).

    Args:
        solved: The SolvedTile.
        camera: ``leap.camera.Intrinsics`` of the episode's environment.
        body_xyz: Body centre [m], shape (3,). body_rot: body-to-world rotation, shape (3, 3).
        pan, tilt: Gimbal angles [rad]. marker_z: goal-marker centre height [m].
        backend: leap backend name (default ``get_backend()``).

    Returns:
        ``(zdepth [m] with NaN for misses, goal mask)``, shapes (H, W) float32 / bool.
    """
    from leap.learn.env import TilePool
    from leap.learn.env.camera import CameraRig, camera_pose

    pool = TilePool.from_tiles([solved], backend=backend)
    rig = CameraRig(camera)
    origin, rot = camera_pose(
        torch.as_tensor(body_xyz, dtype=torch.float32)[None],
        torch.as_tensor(body_rot, dtype=torch.float32)[None],
        torch.tensor([pan], dtype=torch.float32),
        torch.tensor([tilt], dtype=torch.float32),
    )
    gx, gy = (float(v) for v in solved.tile.goal_xy)
    goals = torch.tensor([[gx, gy, float(marker_z), C.GOAL_RADIUS]], dtype=torch.float32)
    ranges, hit = rig.raycast(pool.backend, pool.scene, torch.zeros(1, dtype=torch.int64), origin, rot, goals)
    z = (ranges[0] * rig.cos).numpy()
    z = np.where(np.isfinite(z) & (ranges[0].numpy() > 0), z, np.nan).astype(np.float32)
    shape = (camera.height, camera.width)
    return z.reshape(shape), hit[0].numpy().astype(bool).reshape(shape)


def plot_episode_strip(
    trace,
    run,
    solved,
    path: str | os.PathLike,
    *,
    frames: int = 5,
    backend: str | None = None,
    title: str = "",
) -> Path:
    """Frames of one episode: depth, fine and coarse belief μ̂ (observed cells), gaze on the map.

    Args:
        trace: ``EpisodeTrace`` recorded with belief maps (``bm_fine``, ``bm_coarse``).
        run: The ``Run`` (its ``env.camera`` gives the image size).
        solved: The SolvedTile the episode ran on.
        path: PNG destination.
        frames: Number of frames, evenly spaced over the episode (≥ 1).
        backend: leap backend name for the depth re-render.
        title: Row name shown in the title.
    """
    steps = len(trace.xy)
    if steps == 0 or not trace.bm_fine:
        raise ValueError("trace must hold at least one recorded step with belief maps")
    if int(frames) < 1:
        raise ValueError(f"frames must be ≥ 1, got {frames}")
    idx = sorted(set(np.linspace(0, steps - 1, min(int(frames), steps)).round().astype(int).tolist()))
    a = trace.arrays()
    fig = Figure(figsize=(2.7 * len(idx) + 0.4, 10.5))
    axes = fig.subplots(4, len(idx), squeeze=False)
    # a fixed grid: constrained layout costs seconds for 4 × frames axes and changes nothing here
    # (the right margin holds one colourbar per colour-mapped row)
    fig.subplots_adjust(left=0.05, right=0.9, bottom=0.03, top=0.93, wspace=0.35, hspace=0.3)
    row_images: dict[int, Any] = {}
    fine_r, coarse_r = C.FINE.resolution, C.COARSE.resolution
    t = solved.tile
    for col, k in enumerate(idx):
        xyz = np.array([a["xy"][k, 0], a["xy"][k, 1], a["z"][k]])
        depth, goal = render_depth(
            solved,
            run.env.camera,
            xyz,
            a["rot"][k],
            float(a["pan"][k]),
            float(a["tilt"][k]),
            trace.marker_z,
            backend=backend,
        )
        ax = axes[0, col]
        row_images[0] = ax.imshow(
            depth, cmap="viridis_r", vmin=0, vmax=run.env.camera.max_range, interpolation="nearest"
        )
        if goal.any():
            ax.imshow(np.where(goal, 1.0, np.nan), cmap=_RED, vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"t = {k * run.env.dt:.1f} s · depth", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        for row, (maps, r, name) in enumerate(
            ((trace.bm_fine, fine_r, "fine"), (trace.bm_coarse, coarse_r, "coarse")), start=1
        ):
            mu, count = maps[k][0], maps[k][1]
            ax = axes[row, col]
            half = 16 * r
            # view cell (i, j): i along the heading (up), j to the left (drawn left) (§8)
            # rows i (forward) upwards; columns j at lateral offset (j − 15.5)·r, x axis inverted (left on the left)
            img = np.where(count >= _OBSERVED, mu, np.nan)
            row_images[row] = ax.imshow(
                img,
                origin="lower",
                extent=(-half, half, -half, half),
                cmap="coolwarm",
                vmin=-1.0,
                vmax=1.0,
                interpolation="nearest",
            )
            ax.plot([0], [0], "k^", ms=4)
            ax.set_xlim(half, -half)
            ax.set_title(f"BM {name} μ̂ [m] ({32 * r:.1f} m)", fontsize=8)
            ax.tick_params(labelsize=6)
        ax = axes[3, col]
        row_images[3] = _draw_tile(ax, solved, chain=False)
        xy = a["xy"][: k + 1]
        ax.plot(xy[:, 0], xy[:, 1], color="w", lw=1)
        x0, y0, yaw = a["xy"][k, 0], a["xy"][k, 1], float(a["yaw"][k])
        look = yaw + float(a["pan"][k])
        half_fov = 0.5 * run.env.camera.hfov
        reach = 3.0 * max(0.25, math.cos(float(a["tilt"][k])))
        wedge = [
            (x0, y0),
            (x0 + reach * math.cos(look - half_fov), y0 + reach * math.sin(look - half_fov)),
            (x0 + reach * math.cos(look + half_fov), y0 + reach * math.sin(look + half_fov)),
        ]
        ax.add_patch(Polygon(wedge, closed=True, fc="cyan", ec="cyan", alpha=0.35))
        ax.plot([x0], [y0], "o", color="cyan", mec="k", ms=4)
        span = 4.0
        ax.set_xlim(max(0, x0 - span), min(t.extent[0], x0 + span))
        ax.set_ylim(max(0, y0 - span), min(t.extent[1], y0 + span))
        ax.set_title(
            f"gaze pan {math.degrees(a['pan'][k]):+.0f}°, tilt {math.degrees(a['tilt'][k]):+.0f}°", fontsize=8
        )
        ax.tick_params(labelsize=6)
    cb_labels = ("z-depth [m]", "μ̂ [m] (fine)", "μ̂ [m] (coarse)", "terrain height [m]")
    for row, label in enumerate(cb_labels):
        pos = axes[row, -1].get_position()
        cax = fig.add_axes((0.925, pos.y0, 0.012, pos.height))
        cb = fig.colorbar(row_images[row], cax=cax)
        cb.set_label(label, fontsize=7)
        cb.ax.tick_params(labelsize=6)
    fig.suptitle(
        f"{title}: {trace.family} layout {trace.layout}, episode {trace.episode} ({trace.outcome}) — "
        f"exact depth (goal hits red), belief maps (unobserved blank, heading up), gaze wedge",
        fontsize=9,
    )
    return save_png(fig, path)


# -- training curves ------------------------------------------------------------------------------
CURVE_PANELS: tuple[tuple[str, str], ...] = (
    ("difficulty", "curriculum difficulty d"),
    ("success_rate", "success rate"),
    ("fall_rate", "fall rate"),
    ("episode_return", "episode return"),
)
"""(scalar, axis label) of the four panels of :func:`plot_training_curves`."""


def read_training_log(log_dir: str | os.PathLike) -> dict[str, list[float]]:
    """The scalars a ``leap-train`` run logged: ``{"step": [...], name: [...], ...}``, one entry per
    iteration, in step order (a resumed run's iterations continue the lists).

    Reads ``metrics.jsonl`` when present (written when tensorboard is not installed), else every
    ``events.out.tfevents.*`` file of the directory (needs the ``tensorboard`` package).

    Raises:
        FileNotFoundError: the directory holds neither.
        ImportError: only event files are there and tensorboard is not installed.
    """
    log_dir = Path(log_dir)
    jsonl = log_dir / "metrics.jsonl"
    rows: dict[int, dict[str, float]] = {}
    if jsonl.is_file():
        for line in jsonl.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                rows.setdefault(int(rec.pop("step")), {}).update(rec)
    else:
        events = sorted(log_dir.glob("events.out.tfevents.*"))
        if not events:
            raise FileNotFoundError(f"{str(log_dir)!r} holds no metrics.jsonl and no TensorBoard event file")
        try:
            from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
        except ImportError as e:
            raise ImportError(
                f"reading the event files of {str(log_dir)!r} needs the tensorboard package"
            ) from e
        for path in events:
            acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
            acc.Reload()
            for tag in acc.Tags()["scalars"]:
                for ev in acc.Scalars(tag):
                    rows.setdefault(int(ev.step), {})[tag] = float(ev.value)
    steps = sorted(rows)
    names = sorted({k for r in rows.values() for k in r})
    out: dict[str, list[float]] = {"step": [float(s) for s in steps]}
    for k in names:
        out[k] = [rows[s].get(k, math.nan) for s in steps]
    return out


EXTRA_CURVE_PANELS: tuple[tuple[str, str], ...] = (
    ("action_std", "action σ (mean of controlled channels)"),
    ("timeout_step_share", "step share of timed-out episodes"),
)
"""(scalar, axis label) of the panels :func:`plot_training_curves` adds when some run logged them."""
VALIDATION_PANEL = "validation success (fixed d, mean action; ±1 s.e.)"
"""Title of the validation panel of :func:`plot_training_curves` (drawn when some run logged
``val/d{d}/success``, :mod:`leap.learn.curves`)."""
_VAL_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"), ((0, (5, 1, 1, 1)), "v"))


def _smoothed(y: np.ndarray, smooth: int) -> np.ndarray:
    """Trailing moving average over ``smooth`` iterations that skips NaN (1: ``y`` itself)."""
    if smooth <= 1 or not y.size:
        return y
    kernel = np.ones(min(smooth, y.size))
    num = np.convolve(np.nan_to_num(y), kernel)[: y.size]
    den = np.convolve(np.isfinite(y).astype(np.float64), kernel)[: y.size]
    return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def _plot_validation(ax, runs: Mapping[str, Mapping[str, list[float]]], scale: float, unit: str) -> None:
    """Validation success against env steps: one colour per run, one line style per d, markers at
    the logged points only (joined across the iterations without validation), ±1 s.e. band."""
    labels = sorted({lb for log in runs.values() for lb in validation_distances(log)}, key=float)
    style = {lb: _VAL_STYLES[i % len(_VAL_STYLES)] for i, lb in enumerate(labels)}
    for k, (name, log) in enumerate(runs.items()):
        rows = validation_table(log)
        c = _color(name, k)
        for lb in labels:
            mine = [r for r in rows if r["d"] == float(lb)]
            if not mine:
                continue
            x = np.array([r["step"] for r in mine], np.float64) / scale
            p = np.array([r["success"] for r in mine], np.float64)
            se = np.array([std_error(r["success"], r["episodes"]) for r in mine], np.float64)
            ls, marker = style[lb]
            ax.plot(x, p, ls=ls, marker=marker, ms=4, lw=1.3, color=c, alpha=0.9)
            if np.isfinite(se).any():
                ax.fill_between(x, p - se, p + se, color=c, alpha=0.15, lw=0)
    handles = [
        Line2D([], [], color="k", ls=style[lb][0], marker=style[lb][1], ms=4, label=f"d = {lb}")
        for lb in labels
    ]
    ax.legend(handles=handles, loc="best", fontsize=8, title="spawn distance", title_fontsize=8)
    ax.set_title(VALIDATION_PANEL, fontsize=9)
    ax.set_ylabel("validation success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(f"environment steps [{unit}]")
    ax.grid(alpha=0.3)


def plot_training_curves(
    runs: Mapping[str, Mapping[str, list[float]]], *, title: str | None = None, smooth: int = 1
) -> Figure:
    """Training curves of several runs (e.g. the four variants), one line per run in each of the
    :data:`CURVE_PANELS`, against environment steps.

    Runs that logged more get more panels (3 or 4 columns, after the four): the periodic validation
    (:mod:`leap.learn.curves`; success per fixed spawn distance d, next to the curriculum
    difficulty, unsmoothed) when some run has ``val/d{d}/success`` keys, and each of the
    :data:`EXTRA_CURVE_PANELS` that some run logged. A set of runs with none of these draws the
    four panels in 2 × 2.

    Args:
        runs: Name → :func:`read_training_log` result (needs ``step``; a missing scalar leaves its
            panel empty for that run).
        title: Figure title.
        smooth: Trailing moving-average window [iterations] (1: raw) of the per-iteration scalars.

    Returns:
        The figure (save with :func:`save_png`).
    """
    if not runs:
        raise ValueError("runs must name at least one run")
    if smooth < 1:
        raise ValueError(f"smooth must be ≥ 1 iteration, got {smooth}")
    for name, log in runs.items():
        if "step" not in log:
            raise ValueError(f"runs[{name!r}] has no 'step' list")
    top = max((max(log["step"], default=0.0) for log in runs.values()), default=0.0)
    scale, unit = (1e6, "M") if top >= 1e6 else (1e3, "k")
    panels: list[tuple[str, str] | None] = list(CURVE_PANELS)
    if any(validation_distances(log) for log in runs.values()):
        panels.insert(1, None)  # the validation panel, beside the difficulty
    panels += [p for p in EXTRA_CURVE_PANELS if any(p[0] in log for log in runs.values())]
    cols = 2 if len(panels) == 4 else 3 if len(panels) <= 6 else 4
    rows = math.ceil(len(panels) / cols)
    fig = Figure(figsize=(5.5 * cols - 0.5 * (cols - 2), 3.25 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(panels) :]:
        ax.axis("off")
    for k, (name, log) in enumerate(runs.items()):
        steps = np.asarray(log["step"], np.float64)
        for ax, panel in zip(axes, panels, strict=False):
            if panel is None or panel[0] not in log:
                continue
            key, label = panel
            x, y = steps / scale, _smoothed(np.asarray(log[key], np.float64), smooth)
            if panel in EXTRA_CURVE_PANELS:  # may be missing at some iterations: join the logged ones
                x, y = x[np.isfinite(y)], y[np.isfinite(y)]
            ax.plot(x, y, color=_color(name, k), label=name, lw=1.5)
            ax.set_ylabel(label)
            ax.set_xlabel(f"environment steps [{unit}]")
            ax.grid(alpha=0.3)
    if None in panels:
        _plot_validation(axes[panels.index(None)], runs, scale, unit)
    axes[0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return fig
