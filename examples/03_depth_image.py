"""Step 3: one D435 depth image and its goal bits with the NumPy raycast (§7).

The terrain is a solid of columns: cell (ix, iy) is filled from −∞ up to h[iy, ix]. ``raycast``
returns, per ray, the exact distance t to the first point of that solid (+inf: nothing within
10 m) and a goal bit: the ray meets the goal marker sphere (radius 0.5 m) before the terrain.
The camera's z-depth is t·cos(angle to the optical axis); the environment adds noise later.

    python examples/03_depth_image.py [--small] [--out out/tutorial/03_depth_image.png]
"""

import time

import matplotlib.pyplot as plt
import numpy as np
from _common import camera_pose, draw_tile, parse_args, save

import leap
from leap import constants as C
from leap.camera import D435, Intrinsics
from leap.terrain import generate, solve_tile

args = parse_args(__doc__, "03_depth_image")
r = 0.1 if args.small else C.TILE_RESOLUTION
cam = Intrinsics(width=40, height=24) if args.small else D435  # same field of view, fewer pixels
tile = generate("islands", seed=0, resolution=r)
chain = solve_tile(generate("islands", seed=0, resolution=0.2)).chain  # same layout, coarse grid

# A pose on the chain, 30 % of the way from the goal, facing the goal, camera tilted 15° down.
xy = chain.at_difficulty(0.3)
yaw = float(np.arctan2(tile.goal_xy[1] - xy[1], tile.goal_xy[0] - xy[0]))
origin, rotation = camera_pose(xy, float(tile.height_at(xy)), yaw, pan=0.0, tilt=np.radians(-15))
goals = np.array([[*tile.goal_xyz, C.GOAL_RADIUS]], np.float32)  # sphere centre xyz, radius

be = leap.get_backend("numpy")
scene = be.scene(tile.heights[None], resolution=r)  # (T, H, W): here one tile
t0 = time.perf_counter()
ranges, goal_hit = be.raycast(
    scene, np.zeros(1, np.int64), origin, rotation, cam.directions(), goals, max_range=cam.max_range
)
seconds = time.perf_counter() - t0
depth = (ranges[0] * cam.zdepth_factor()).reshape(cam.height, cam.width)  # row 0 = top of image
bits = goal_hit[0].reshape(cam.height, cam.width)
hit = np.isfinite(depth)

print(f"camera at ({origin[0, 0]:.2f}, {origin[0, 1]:.2f}, {origin[0, 2]:.2f}) m, yaw {np.degrees(yaw):.1f}°")
print(
    f"{cam.width} × {cam.height} px = {cam.num_rays} rays on {tile.shape[1]} × {tile.shape[0]} cells, "
    f"raycast {seconds * 1e3:.0f} ms"
)
print(
    f"terrain hits {hit.mean():.1%}; z-depth {depth[hit].min():.2f} … {depth[hit].max():.2f} m, "
    f"median {np.median(depth[hit]):.2f} m"
)
print(
    f"goal bits {int(bits.sum())} px; goal {np.linalg.norm(goals[0, :3] - origin[0]):.2f} m from the camera"
)

fig, axes = plt.subplots(1, 3, figsize=(13, 3.2), layout="constrained")
draw_tile(axes[0], tile)
for s in (-1, 1):  # the horizontal field of view
    a = yaw + s * cam.hfov / 2
    axes[0].plot(
        [origin[0, 0], origin[0, 0] + 4 * np.cos(a)], [origin[0, 1], origin[0, 1] + 4 * np.sin(a)], "r"
    )
axes[0].plot(*tile.goal_xy, "*", color="lime", mec="k", ms=13)
axes[0].set_title("pose (red: field of view) and goal ★", fontsize=9)
img = axes[1].imshow(np.where(hit, depth, np.nan), cmap="magma_r", vmin=0, vmax=cam.max_range)
axes[1].set_title("z-depth [m] (white: no hit within 10 m)", fontsize=9)
fig.colorbar(img, ax=axes[1], fraction=0.04)
axes[2].imshow(np.where(hit, depth, np.nan), cmap="gray_r", vmin=0, vmax=cam.max_range)
axes[2].imshow(np.where(bits, 1.0, np.nan), cmap="autumn", vmin=0, vmax=1)
axes[2].set_title(f"goal bits: {int(bits.sum())} px see the marker first", fontsize=9)
for ax in axes[1:]:
    ax.set_xlabel("column")
    ax.set_ylabel("row")
save(fig, args.out)
