"""Step 4: integrate a short trajectory's depth images into the fine and coarse belief maps (§8).

Each scale keeps world-aligned grids of decayed statistics per cell — point count n, Σz, Σz², goal
hits G, visits V — centred on the agent. One ``belief_update`` per control step scrolls the grid
with the agent, decays everything by α (0.93 fine, 0.99 coarse), diffuses n, Σz, Σz² a little,
then adds the new image's terrain points, goal points and the visit. ``belief_view`` turns them
into the policy's yaw-aligned 32 × 32 view with five channels: μ̂ (height relative to the feet),
σ̂ (its uncertainty, 1 m where nothing was seen), n_c, n_g and n_v.

    python examples/04_belief_maps.py [--small] [--out out/tutorial/04_belief_maps.png]
"""

import matplotlib.pyplot as plt
import numpy as np
from _common import camera_pose, parse_args, save

import leap
from leap import constants as C
from leap.backends.numpy.raycast import sphere_entry
from leap.camera import D435, Intrinsics
from leap.terrain import generate, solve_tile

args = parse_args(__doc__, "04_belief_maps")
r, cam, steps = (0.1, Intrinsics(width=40, height=24), 12) if args.small else (C.TILE_RESOLUTION, D435, 30)
tile = generate("islands", seed=0, resolution=r)
chain = solve_tile(generate("islands", seed=0, resolution=0.2)).chain
goal = np.array([[*tile.goal_xyz, C.GOAL_RADIUS]], np.float32)

be = leap.get_backend("numpy")
scene = be.scene(tile.heights[None], resolution=r)
beliefs = {s: be.belief_init(1, scale) for s, scale in (("fine", C.FINE), ("coarse", C.COARSE))}
dirs = cam.directions()
path = chain.at_difficulty(np.linspace(0.35, 0.15, steps))  # ~0.1 m apart: 1 m/s at 10 Hz
for k, xy in enumerate(path):
    ahead = path[min(k + 1, steps - 1)] - path[max(k - 1, 0)]
    yaw = float(np.arctan2(ahead[1], ahead[0]))  # walk along the chain
    to_goal = np.arctan2(tile.goal_xy[1] - xy[1], tile.goal_xy[0] - xy[0]) - yaw
    pan = np.angle(np.exp(1j * to_goal)) + np.radians(35) * np.sin(2 * np.pi * k / steps)  # look around
    z = float(tile.height_at(xy))
    origin, rot = camera_pose(xy, z, yaw, pan=np.clip(pan, -C.PAN_LIMIT, C.PAN_LIMIT), tilt=np.radians(-15))
    ranges, goal_hit = be.raycast(scene, np.zeros(1, np.int64), origin, rot, dirs, goal)
    # Back-project: the terrain point of ray p is origin + t·(R·dir_p); the goal point is where the
    # ray enters the sphere. (The environment also adds range noise here, leap.learn.env.camera.)
    world = np.einsum("ij,pj->pi", rot[0], dirs).astype(np.float64)  # (P, 3) world ray directions
    ok = np.isfinite(ranges[0]) & (ranges[0] > 0)  # a hit (not a miss, not inside a column)
    o, spheres = np.repeat(origin, len(dirs), 0).astype(np.float64), np.repeat(goal, len(dirs), 0)
    t_goal = sphere_entry(o, world, spheres)  # the reference's own helper
    pts = np.float32([origin[0] + np.where(ok, ranges[0], 0.0)[:, None] * world])  # (1, P, 3)
    goal_pts = np.float32([origin[0] + np.where(goal_hit[0], t_goal, 0.0)[:, None] * world])
    agent = np.float32([xy])
    for state in beliefs.values():
        if k == 0:  # clear the grid and centre it on the agent
            be.belief_reset(state, np.ones(1, bool), agent)
        be.belief_update(
            state, agent_xy=agent, points=pts, point_mask=ok[None], goal_points=goal_pts, goal_mask=goal_hit
        )
    print(f"step {k:2d}: xy ({xy[0]:.2f}, {xy[1]:.2f}), {ok.sum()} terrain, {goal_hit.sum()} goal points")

yaw_, foot = np.float32([yaw]), np.float32([z])  # the last pose: the view the policy would get
views = {n: be.belief_view(s, agent_xy=agent, yaw=yaw_, foot_z=foot)[0] for n, s in beliefs.items()}
titles = ("μ̂ [m]", "σ̂ [m]", "n_c (points)", "n_g (goal hits)", "n_v (visits)")
fig, axes = plt.subplots(2, 5, figsize=(13, 5.6), layout="constrained")
for row, (name, view) in zip(axes, views.items(), strict=True):
    scale = beliefs[name].scale
    half = scale.view * scale.resolution / 2
    seen = view[2] > 0.05
    print(
        f"{name} ({scale.resolution:g} m cells, {2 * half:.1f} m view): {seen.mean():.0%} of the view seen,"
    )
    print(f"  σ̂ there {view[1][seen].mean():.2f} m; Σ n_g {view[3].sum():.1f}; max n_v {view[4].max():.2f}")
    for c, ax in enumerate(row):
        # view[c, i, j]: i along the heading, j to the left; drawn with the heading up.
        kw = dict(vmin=-1, vmax=1, cmap="coolwarm") if c == 0 else dict(cmap="viridis", vmin=0)
        img = ax.imshow(view[c][::-1, ::-1], extent=(half, -half, -half, half), **kw)
        ax.set_title(f"{name} · {titles[c]}", fontsize=9)
        ax.set_xlabel("to the left [m]", fontsize=8)
        fig.colorbar(img, ax=ax, fraction=0.046)
    row[0].set_ylabel("ahead [m]")
save(fig, args.out)
