"""Step 5: step the navigation environment with the scripted planner and with a shipped policy (§5–§11).

``NavEnv`` does steps 1–4 of this tutorial every control step (dt = 0.1 s): it moves the body and
the gimbal by the action, renders the depth image, updates both belief maps and returns the
observation (robot state, the two 5 × 32 × 32 belief views, ...). The ``ChainPlanner`` is a
privileged baseline that follows the true φ's waypoint chain; the shipped ``active`` policy (the
``cpu`` set: 0.35 M CPU training steps) sees only the robot state and the belief maps.

    python examples/05_rollout.py [--small] [--out out/tutorial/05_rollout.png]
"""

from dataclasses import replace

import matplotlib.pyplot as plt
import numpy as np
import torch
from _common import draw_tile, parse_args, save

from leap import constants as C
from leap.learn.env import NavEnv
from leap.learn.env.dynamics import squash_actions
from leap.learn.evaluate.runs import load_policy_run
from leap.learn.planner import ChainPlanner, PlannerConfig
from leap.terrain import generate, solve_tile

args = parse_args(__doc__, "05_rollout")
torch.set_num_threads(1)
difficulty, max_steps = (0.1, 60) if args.small else (0.3, None)  # None: the §5 time budget
run = load_policy_run("shipped:active", device="cpu")  # weights + the env config it was trained in
seed = C.HELDOUT_SEED_OFFSET  # a held-out layout, never seen in training
solved = solve_tile(generate("islands", seed, resolution=run.resolution), backend="numpy")
env_cfg = replace(run.env, num_envs=1, initial_difficulty=difficulty, curriculum_step=0.0)

paths = {}
controllers = {"planner": ChainPlanner(PlannerConfig(gaze="active")), "policy": run.make_controller()}
for name, controller in controllers.items():
    env = NavEnv(env_cfg, [solved], backend="numpy", device="cpu", seed=0)  # same seed: same spawn
    obs = env.reset()
    controller.reset(env, torch.ones(1, dtype=torch.bool))
    xy, outcome = [env.xy[0].tolist()], "running"
    for step in range(1, (max_steps or int(env.budget[0])) + 1):
        action = controller.act(env, obs)  # raw actions (N, 4)
        if step == 1:
            print(f"{name}: observation", {k: tuple(v.shape) for k, v in obs.items()})
            v, yaw_rate, pan_rate, tilt_rate = squash_actions(action)[0].tolist()  # what the body gets
            print(f"{name}: first raw action", [round(a, 2) for a in action[0].tolist()])
            print(
                f"  → v {v:.2f} m/s, ψ̇ {yaw_rate:+.2f} rad/s, pan {pan_rate:+.2f}, tilt {tilt_rate:+.2f} rad/s"
            )
        obs, reward, terminated, truncated, info = env.step(action)
        if info["done"][0]:  # the env has already reset in place: read the end state from info
            xy.append(info["final_xy"][0].tolist())
            outcome = next(k for k in ("success", "fall", "timeout") if info[k][0])
            break
        xy.append(env.xy[0].tolist())
    phi_end = float(solved.phi_at(np.clip(xy[-1], 0, np.array(solved.tile.extent) - 1e-3)))
    paths[name] = np.array(xy)
    print(f"{name}: {outcome} after {step} steps ({step * C.DT:.1f} s) from ({xy[0][0]:.2f}, {xy[0][1]:.2f})")
    print(f"  φ {float(solved.phi_at(xy[0])):.2f} → {phi_end:.2f} m (success: φ < {C.R_GOAL} m)")

fig, ax = plt.subplots(figsize=(8, 5))
draw_tile(ax, solved.tile, solved.feasible)
ax.plot(*solved.chain.points.T, ":", color="w", lw=1, label="waypoint chain (true φ)")
for (name, p), colour in zip(paths.items(), ("orange", "red"), strict=True):
    ax.plot(
        p[:, 0], p[:, 1], color=colour, lw=4 if name == "planner" else 2, label=f"{name} ({len(p) - 1} steps)"
    )
    ax.plot(*p[-1], "x", color=colour, ms=9, mew=2)
ax.plot(*paths["planner"][0], "o", mfc="none", mec="cyan", mew=2, ms=10, label=f"spawn (d = {difficulty})")
ax.plot(*solved.tile.goal_xy, "*", color="lime", mec="k", ms=15, label="goal")
ax.legend(loc="lower left", fontsize=8)
ax.set_title(f"islands held-out seed {seed}: chain planner vs shipped active policy", fontsize=9)
save(fig, args.out)
