"""Step 6: the same calls on the accelerated backends, timed, and a conformance check by hand.

``leap.get_backend(name)`` (``get_backend()`` reads ``LEAP_BACKEND``) returns another implementation
of the same operations; NumPy arrays in give NumPy arrays out (Taichi and Warp also take torch
tensors, CPU or CUDA). Each must match the NumPy reference within the conformance suite's tolerance
table (conformance/tolerances.py), applied here by hand to φ (eikonal) and to the raycast ranges.

    python examples/06_backends.py [--small] [--out out/tutorial/06_backends.png]
"""

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import camera_pose, parse_args, save, timed

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: conformance/
import leap
from conformance.tolerances import tolerance
from leap import constants as C
from leap.camera import D435, Intrinsics
from leap.terrain import generate
from leap.terrain.cost import cost_fields, feasible_mask, goal_mask_for

args = parse_args(__doc__, "06_backends")
r, n_envs, cam = (0.2, 2, Intrinsics(width=40, height=24)) if args.small else (0.1, 8, D435)
tile = generate("islands", seed=0, resolution=r)
feasible = feasible_mask(tile.heights, resolution=r)  # the eikonal inputs, as in step 2
cost, slope = cost_fields(tile.heights, feasible, resolution=r)
goal = goal_mask_for(tile.shape, tile.goal_xy, resolution=r)
xy = np.float32(tile.spawn_xy) + np.linspace([-1, -1], [1, 1], n_envs, dtype=np.float32)  # near the spawn
poses = [camera_pose(p, float(tile.height_at(p)), tile.spawn_yaw + k, tilt=-0.3) for k, p in enumerate(xy)]
origins, rotations = (np.concatenate(a) for a in zip(*poses, strict=True))
goals = np.tile(np.float32([*tile.goal_xyz, C.GOAL_RADIUS]), (n_envs, 1))
tiles, dirs = np.zeros(n_envs, np.int64), cam.directions()


def run_all(be):
    t = {}  # op → (first call, best of 3) [s]
    scene, t["scene"] = timed(lambda: be.scene(tile.heights[None], resolution=r))  # Warp compiles here
    (ranges, _), t["raycast"] = timed(lambda: be.raycast(scene, tiles, origins, rotations, dirs, goals))
    ok = np.isfinite(ranges) & (ranges > 0)
    points = origins[:, None] + np.where(ok, ranges, 0)[..., None] * np.einsum("nij,pj->npi", rotations, dirs)
    state, no_goal = be.belief_init(n_envs, C.FINE), np.zeros((n_envs, 0, 3), np.float32)  # Q = 0 goal points
    be.belief_reset(state, np.ones(n_envs, bool), xy)
    kw = dict(agent_xy=xy, points=points.astype(np.float32), point_mask=ok, goal_points=no_goal)
    _, t["belief_update"] = timed(lambda: be.belief_update(state, **kw, goal_mask=no_goal[..., 0] > 0))
    res, t["eikonal"] = timed(lambda: be.eikonal_solve(cost[None], slope[None], goal[None], resolution=r))
    return {"ranges": ranges, "phi": res.phi[0]}, t


def out_of_tolerance(op, output, cand, ref):
    """Elements with |c − r| > atol + rtol·|r| (±inf must be equal), the suite's rule; and max |c − r|.
    (The suite also excuses up to 0.1 % of rays that it proves to graze a column; φ gets no excuse.)"""
    tol = tolerance(op, output)  # the conformance suite's table entry
    finite = np.isfinite(ref) & np.isfinite(cand)
    diff = np.abs(np.where(finite, cand, 0).astype(np.float64) - np.where(finite, ref, 0))
    bad = np.where(finite, diff > tol.atol + tol.rtol * np.abs(np.where(finite, ref, 0)), cand != ref)
    return int(bad.sum()), float(diff.max()), tol


print(
    f"{n_envs} × {cam.num_rays} rays, {n_envs} fine belief grids, φ on {tile.shape[1]}×{tile.shape[0]} cells"
)
results, times = {}, {}
for name in ("numpy", "taichi", "warp"):
    try:
        be = leap.get_backend(name)
    except leap.BackendError as e:
        print(f"{name}: skipped, not installed here ({e.__cause__ or e})")
        continue
    results[name], times[name] = run_all(be)
    for op, (first, best) in times[name].items():
        print(f"{name:6s} {op:13s} first call {first * 1e3:8.1f} ms, best of 3 {best * 1e3:8.1f} ms")

for name in [n for n in results if n != "numpy"]:
    for op, output in (("raycast", "ranges"), ("eikonal", "phi")):
        bad, worst, tol = out_of_tolerance(op, output, results[name][output], results["numpy"][output])
        verdict = f"{bad} of {results[name][output].size} out of tolerance: {'FAIL' if bad else 'PASS'}"
        print(f"{name} {op}/{output}: max |Δ| {worst:.2e} (atol {tol.atol:g}, rtol {tol.rtol:g}); {verdict}")

fig, ax = plt.subplots(figsize=(7, 3.2))
ops = list(times["numpy"])
for k, name in enumerate(times):
    ax.bar(np.arange(len(ops)) + 0.27 * (k - 1), [times[name][op][1] * 1e3 for op in ops], 0.27, label=name)
ax.set(xticks=range(len(ops)), xticklabels=ops, yscale="log", ylabel="best of 3 calls [ms]")
ax.set_title("the same calls on each backend (CPU; after the compiling first call)", fontsize=9)
ax.legend()
save(fig, args.out)
