"""Step 1: one terrain tile of each of the five families (§1, §2).

A tile is a 16 × 10 m heightmap ``h[iy, ix]`` (cell (ix, iy) covers x ∈ [ix·r, (ix+1)·r)), a spawn
x0* and a goal. ``generate(family, seed)`` is a pure function of its arguments; the resolution only
changes how finely the same layout is sampled. The figure shows the heights, the cells a body
centre may not occupy (§3: a 3 × 3 height range above Δh_max = 0.4 m, grown by the 0.15 m
footprint), the spawn and the goal.

    python examples/01_terrains.py [--small] [--out out/tutorial/01_terrains.png]
"""

import matplotlib.pyplot as plt
from _common import draw_tile, parse_args, save

from leap import constants as C
from leap.terrain import FAMILY_SPECS, generate
from leap.terrain.cost import feasible_mask, untraversable

args = parse_args(__doc__, "01_terrains")
r = 0.1 if args.small else C.TILE_RESOLUTION  # 160 × 100 cells, or the native 640 × 400

fig, axes = plt.subplots(1, len(C.FAMILIES), figsize=(3.2 * len(C.FAMILIES), 2.6))
for ax, family in zip(axes, C.FAMILIES, strict=True):
    tile = generate(family, seed=0, resolution=r)
    h = tile.heights
    feasible = feasible_mask(h, resolution=r)
    core = untraversable(h, dh_max=C.DH_MAX)
    print(f"{tile.describe()}")
    print(
        f"  {FAMILY_SPECS[family].summary}\n"
        f"  cells {h.shape[1]} × {h.shape[0]}, heights {h.min():+.2f} … {h.max():+.2f} m, "
        f"untraversable {core.mean():.1%}, feasible {feasible.mean():.1%}"
    )
    img = draw_tile(ax, tile, feasible)  # grey: not feasible for the body centre
    ax.plot(*tile.spawn_xy, "o", mfc="none", mec="cyan", mew=2, ms=8)
    ax.plot(*tile.goal_xy, "*", color="lime", mec="k", ms=13)
    ax.set_title(f"{family} · seed 0", fontsize=9)
    ax.set_xticks([0, 8, 16])
    ax.set_yticks([0, 5, 10])
fig.colorbar(img, ax=axes, fraction=0.01, pad=0.01, label="height [m]")
fig.suptitle("Five terrain families: heights, infeasible (grey), spawn ○, goal ★", fontsize=10)
save(fig, args.out)
