"""A shipped policy in a closed loop whose belief maps come from depth frames (leap.belief.BeliefMapper).

The NavEnv is only the world: it moves the body and gimbal and gives the robot state. Each step,
this script renders a depth image and goal mask at the camera's pose (standing in for a robot
log: image + pose + goal detections), turns them into bm_fine / bm_coarse with a BeliefMapper —
never reading the environment's own maps — and lets the policy act on them. (The shipped `cpu`
policies are small-budget demonstrations: expect wandering, not the paper's success rates.)

    python examples/closed_loop_from_frames.py [--small] [--steps 40] [--out out/closed_loop.png]
"""

import argparse
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import torch

from leap.belief import BeliefMapper
from leap.constants import GOAL_RADIUS
from leap.learn.env import NavEnv
from leap.learn.env.camera import camera_pose
from leap.learn.evaluate.runs import load_policy_run
from leap.terrain.cache import load_or_solve
from leap.terrain.figures import draw_solved

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--policy", default="shipped:active", help="checkpoint, policy file or shipped:<variant>")
p.add_argument("--family", default="islands")
p.add_argument("--seed", type=int, default=0, help="tile seed")
p.add_argument("--steps", type=int, default=40)
p.add_argument("--small", action="store_true", help="10 steps (CI, as the tutorial scripts)")
p.add_argument("--out", default="out/closed_loop.png")
args = p.parse_args()
steps = min(args.steps, 10) if args.small else args.steps
torch.set_num_threads(1)

run = load_policy_run(args.policy)  # the cpu set: 40 × 24 px depth images, 0.1 m tiles
solved = load_or_solve(args.family, args.seed, resolution=run.resolution, backend="numpy")
env = NavEnv(replace(run.env, num_envs=1, initial_difficulty=0.3), [solved], backend="numpy", seed=1)
mapper = BeliefMapper(env.cfg.camera, backend="numpy")  # z-depth along the optical axis, like a D435
noise = torch.Generator().manual_seed(7)


def frame():
    """The 'robot log' entry of this step: depth (H, W) [m], camera pose, goal mask (H, W)."""
    xyz = torch.cat([env.xy, env.z[:, None]], dim=1)
    origin, rot = camera_pose(xyz, env.rot, env.pan, env.tilt)  # camera-to-world (x fwd, y left, z up)
    goals = torch.cat([env.pool.goal_xy[env.tile], env.marker_z[:, None], torch.full((1, 1), GOAL_RADIUS)], 1)
    f = env.rig.render(env.backend, env.pool.scene, env.tile, origin, rot, goals, noise)
    shape = (env.cfg.camera.height, env.cfg.camera.width)
    return f.zdepth[0].reshape(shape), origin[0], rot[0], f.goal_mask[0].reshape(shape)


obs = env.reset()
path, actions = [env.xy[0].tolist()], []
for t in range(steps):
    depth, position, rotation, goal = frame()
    maps = mapper.update(
        depth, position, rotation, goal_mask=goal, body_xy=env.xy[0], body_yaw=env.yaw[0], foot_z=env.z[0]
    )
    policy_obs = {"robot": obs["robot"], **{k: v[None] for k, v in maps.items()}}
    with torch.no_grad():
        a = run.policy.act_deterministic(policy_obs)
    obs, _, _, _, info = env.step(a)
    actions.append(a[0].tolist())
    fine = maps["bm_fine"]
    acts = " ".join(f"{x:+.3f}" for x in actions[-1])
    print(
        f"step {t:3d}  raw action (v, yaw, pan, tilt rates) {acts}  n_c {fine[2].sum():6.1f}  n_g {fine[3].sum():5.1f}"
    )
    done = bool(info["done"][0])
    path.append((info["final_xy"] if done else env.xy)[0].tolist())
    if done:
        print("episode over:", [k for k in ("success", "fall", "timeout") if bool(info[k][0])])
        break

fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.5, 1]})
draw_solved(ax0, solved, title=f"{args.family} seed {args.seed}: {args.policy} on BeliefMapper maps")
ax0.plot(*zip(*path, strict=True), "-o", color="white", ms=2.5, lw=1.5, label="trajectory")
ax0.plot(*path[0], "s", color="cyan", ms=7, label="start")
ax0.legend(loc="upper right", fontsize=8)
for i, name in enumerate(("v", "yaw rate", "pan rate", "tilt rate")):
    ax1.plot([a[i] for a in actions], label=name)
ax1.set(xlabel="step (0.1 s)", ylabel="raw action (before tanh squash)", title="actions per step")
ax1.legend(fontsize=8)
Path(args.out).parent.mkdir(parents=True, exist_ok=True)
fig.tight_layout()
fig.savefig(args.out, dpi=110)
print(f"wrote {args.out}")
