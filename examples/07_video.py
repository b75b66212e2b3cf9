"""Step 7: a picture that moves — an animation of a policy's episodes, one frame per control step.

Each frame shows the top-down map (the tile's heights, the trajectory so far, the body heading, the
ground footprint of the camera's view from pan, tilt and the field of view, the goal) beside the
depth image the environment rendered at that step and the five channels of the fine belief map the
policy sees. The script steps a ``NavEnv`` itself and records the state per step; it catches the
depth image by wrapping ``env.rig.render`` (the call of ``NavEnv._sense``). It writes MP4 when
ffmpeg is installed, else GIF (``leap.learn.video.write_episode_video``).

    python examples/07_video.py [--small] [--checkpoint shipped:active] [--episodes 2] [--steps 120]
                                [--out out/tutorial/07_video.gif]
"""

import argparse
from dataclasses import replace
from pathlib import Path

import torch

from leap import constants as C
from leap.learn.env import NavEnv
from leap.learn.evaluate.runs import load_policy_run
from leap.learn.video import VideoEpisode, VideoFrame, write_episode_video
from leap.terrain import generate, solve_tile

p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
p.add_argument("--small", action="store_true", help="1 episode, ≤ 15 steps, small figure (CI)")
p.add_argument(
    "--out", type=Path, default=Path("out/tutorial/07_video.gif"), help="animation (suffix follows)"
)
p.add_argument("--checkpoint", default="shipped:active", help="leap-train checkpoint or shipped:<variant>")
p.add_argument("--episodes", type=int, default=2)
p.add_argument("--steps", type=int, default=None, help="cap per episode (default: the §5 time budget)")
args = p.parse_args()
torch.set_num_threads(1)
episodes, cap = (1, min(args.steps or 15, 15)) if args.small else (args.episodes, args.steps)
run = load_policy_run(args.checkpoint, device="cpu")  # weights + the env config it was trained in
solved = solve_tile(generate("islands", C.HELDOUT_SEED_OFFSET, resolution=run.resolution), backend="numpy")
env_cfg = replace(run.env, num_envs=1, initial_difficulty=0.2, curriculum_step=0.0)
env = NavEnv(env_cfg, [solved], backend="numpy", device="cpu", seed=0)
cam = run.env.camera

last = {}  # the latest DepthFrame NavEnv rendered
render = env.rig.render


def recording_render(*a, **kw):
    last["frame"] = frame = render(*a, **kw)
    return frame


env.rig.render = recording_render
controller = run.make_controller()
recorded = []
for ep in range(episodes):
    obs = env.reset()  # a new spawn per episode (renders the first image)
    controller.reset(env, torch.ones(1, dtype=torch.bool))
    video, outcome = VideoEpisode(solved.tile), "running"
    for _ in range(cap or int(env.budget[0])):
        xy = env.xy[0].numpy().copy()
        depth = last["frame"].zdepth[0].reshape(cam.height, cam.width).numpy().copy()
        cam_z = float(env.z[0]) + C.CAMERA_OFFSET[2] - float(solved.tile.height_at(xy))
        bm = obs["bm_fine"][0].numpy().copy()
        pose = float(env.yaw[0]), float(env.pan[0]), float(env.tilt[0])
        video.frames.append(VideoFrame(xy, *pose, depth=depth, bm_fine=bm, height=cam_z))
        obs, reward, terminated, truncated, info = env.step(controller.act(env, obs))
        if info["done"][0]:  # the env has reset in place: the next image is the next spawn's
            outcome = next(k for k in ("success", "fall", "timeout") if info[k][0])
            break
    d0 = float(solved.phi_at(video.frames[0].xy))
    video.caption = f"{args.checkpoint}, episode {ep}: {outcome}"
    print(f"episode {ep}: {outcome} after {len(video.frames)} steps; φ at spawn {d0:.2f} m")
    print(f"  seen in the last fine map: {(video.frames[-1].bm_fine[2] > 0.05).mean():.0%} of the cells")
    recorded.append(video)

size = (9.0, 3.4) if args.small else (12.0, 4.6)
kw = dict(hfov=cam.hfov, vfov=cam.vfov, max_range=cam.max_range, figsize=size, dpi=64 if args.small else 80)
path = write_episode_video(recorded, args.out, fps=10, **kw)
print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB, {sum(len(v.frames) for v in recorded)} frames)")
