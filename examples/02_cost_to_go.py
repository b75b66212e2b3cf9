"""Step 2: the cost-to-go φ with the eikonal op, and the waypoint chain (§3, §4, §5).

φ(x) is the least cost of walking from x to the goal, with the running cost
c(x, d) = a(x) + (s(x)·d)²: a ≥ 1 grows near infeasible ground (clearance), s = sqrt(w_h)·∇h
charges climbing along the step d. The backend solves it by Jacobi sweeps of the 8-neighbour
triangle update until max |Δφ| < tol; the chain is the descent on φ from the spawn x0* to the goal,
and a curriculum spawn at difficulty d is the chain point at fraction d of its length from the goal.

    python examples/02_cost_to_go.py [--small] [--out out/tutorial/02_cost_to_go.png]
"""

import time

import matplotlib.pyplot as plt
import numpy as np
from _common import parse_args, save

import leap
from leap.terrain import generate
from leap.terrain.chain import trace_chain
from leap.terrain.cost import cost_fields, feasible_mask, goal_mask_for

args = parse_args(__doc__, "02_cost_to_go")
r = 0.2 if args.small else 0.1  # the planning grid (training solves tiles at 0.1 m)
tile = generate("islands", seed=0, resolution=r)

# The three inputs of the op, batched over T = 1 tile: cost a (T, H, W) with +inf on infeasible
# cells, slope s (T, H, W, 2), and the goal mask where φ = 0.
feasible = feasible_mask(tile.heights, resolution=r)
cost, slope = cost_fields(tile.heights, feasible, resolution=r)
goal = goal_mask_for(tile.shape, tile.goal_xy, resolution=r)

be = leap.get_backend("numpy")  # the reference; 06_backends.py swaps in taichi / warp
t0 = time.perf_counter()
res = be.eikonal_solve(cost[None], slope[None], goal[None], resolution=r)
seconds = time.perf_counter() - t0
phi = res.phi[0]
chain = trace_chain(phi, cost, slope, resolution=r, start_xy=tile.spawn_xy)
ix, iy = tile.cell_of(tile.spawn_xy)
phi_spawn = float(phi[iy, ix])

print(f"{tile.describe()}; grid {tile.shape[1]} × {tile.shape[0]}")
print(
    f"eikonal (numpy): {int(res.sweeps[0])} sweeps, residual {float(res.residual[0]):.2e} m, {seconds:.2f} s"
)
print(f"reachable cells {np.isfinite(phi).mean():.1%}; φ(x0*) = {phi_spawn:.2f} m")
print(
    f"straight line {np.hypot(*np.subtract(tile.goal_xy, tile.spawn_xy)):.2f} m, "
    f"chain {chain.length:.2f} m in {len(chain.points)} points"
)
for d in (1.0, 0.5, 0.1):
    x, y = chain.at_difficulty(d)
    print(f"  spawn at d = {d:.1f}: ({x:.2f}, {y:.2f}) m")

ex, ey = tile.extent
fig, ax = plt.subplots(figsize=(8, 5))
shown = np.where(np.isfinite(phi), phi, np.nan)
img = ax.imshow(shown, origin="lower", extent=(0, ex, 0, ey), cmap="viridis", interpolation="nearest")
ax.imshow(
    np.where(np.isfinite(phi), np.nan, 0.0),
    origin="lower",
    extent=(0, ex, 0, ey),
    cmap="gray",
    vmin=0,
    vmax=1,
    interpolation="nearest",
)
xs, ys = (np.arange(tile.shape[1]) + 0.5) * r, (np.arange(tile.shape[0]) + 0.5) * r
ax.contour(xs, ys, shown, levels=np.arange(1.0, np.nanmax(shown), 1.0), colors="w", linewidths=0.4)
p = chain.points
ax.plot(p[:, 0], p[:, 1], color="orange", lw=2, label="waypoint chain")
nodes = chain.at_difficulty(np.linspace(0, 1, 11))
ax.plot(nodes[:, 0], nodes[:, 1], "o", color="orange", mec="k", ms=4, label="d = 0, 0.1, …, 1")
ax.plot(*tile.spawn_xy, "o", mfc="none", mec="cyan", mew=2, ms=10, label="spawn x0*")
ax.plot(*tile.goal_xy, "*", color="lime", mec="k", ms=15, label="goal")
ax.legend(loc="lower left", fontsize=8)
ax.set_xlabel("x [m]")
ax.set_ylabel("y [m]")
ax.set_title(f"φ on islands seed 0 at r = {r:g} m (black: unreachable; contours 1 m apart)", fontsize=9)
fig.colorbar(img, ax=ax, fraction=0.03, label="φ [m]")
save(fig, args.out)
