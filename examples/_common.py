"""Shared helpers of the tutorial scripts (docs/tutorial.md): arguments, a camera pose, saving a figure."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # the scripts only write PNG files
import numpy as np

from leap import constants as C


def parse_args(doc: str | None, name: str) -> argparse.Namespace:
    """``--small`` (tiny sizes, a few seconds on a CPU; what CI runs) and ``--out`` (the figure)."""
    p = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0])
    p.add_argument("--small", action="store_true", help="tiny sizes: a few seconds on a CPU (CI)")
    p.add_argument("--out", type=Path, default=Path("out/tutorial") / f"{name}.png", help="PNG to write")
    return p.parse_args()


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def camera_pose(xy, z: float, yaw: float, pan: float = 0.0, tilt: float = 0.0):
    """Camera origin (1, 3) and camera-to-world rotation (1, 3, 3), float32, of a *level* body at
    (x, y, z) with heading ``yaw``: the camera sits ``CAMERA_OFFSET`` (0.3 m ahead, 0.4 m up) in the
    body frame and looks along Rz(pan)·Ry(−tilt) (§6; tilt < 0 looks down). The environment does the
    same with the body rolled and pitched by the terrain (``leap.learn.env.camera.camera_pose``)."""
    body = rot_z(yaw)
    origin = np.array([xy[0], xy[1], z]) + body @ np.array(C.CAMERA_OFFSET)
    rotation = body @ rot_z(pan) @ rot_y(-tilt)
    return origin[None].astype(np.float32), rotation[None].astype(np.float32)


def draw_tile(ax, tile, feasible=None):
    """Draw a tile's heights (one colour scale for every figure) and grey out infeasible cells."""
    extent = (0.0, tile.extent[0], 0.0, tile.extent[1])
    img = ax.imshow(tile.heights, origin="lower", extent=extent, cmap="gist_earth", vmin=-1.9, vmax=1.7)
    if feasible is not None:
        grey = np.where(feasible, np.nan, 1.0)
        ax.imshow(grey, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=2, alpha=0.6)
    return img


def save(fig, path: Path, dpi: int = 80) -> None:
    """Write ``fig`` to ``path`` (parents created) and say where."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")


def timed(fn, repeats: int = 3):
    """``(fn(), (seconds of the first call, best of `repeats` further calls))``: the first call of an
    accelerated backend includes compiling its kernels."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return out, (first, best)
