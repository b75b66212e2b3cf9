"""``leap.belief.BeliefMapper``: belief maps from depth frames and poses equal the environment's.

A small NavEnv (NumPy backend, sensor noise on) renders a short trajectory; every frame the
environment integrates (``CameraRig.render``'s noisy z-depth, the camera pose, the goal bits and
the goal sphere's ranges) is recorded and fed through a BeliefMapper, whose maps must equal the
environment's ``obs["bm_fine"]`` / ``obs["bm_coarse"]`` step by step.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent / "learn" / "env"))
from envtools import flat_heights, make_env, paint, set_pose, solved_tile

import leap
from leap.belief import OPTICAL_TO_CAMERA, BeliefMapper, PinholeCamera, rotation_from_optical
from leap.camera import D435, Intrinsics
from leap.learn.env import camera as cam_mod

TOL = 1e-5
KEYS = ("bm_fine", "bm_coarse")


@pytest.fixture(autouse=True)
def _single_thread(single_thread):
    """Every test here runs single-threaded (the shared ``single_thread`` fixture)."""


@pytest.fixture(scope="module")
def recording():
    """Frames of 2 environments over a reset and 12 steps: per frame the rendered DepthFrame, the
    camera pose, the goal sphere's range per ray, the body pose and the environment's observation."""
    torch.set_num_threads(1)
    h = flat_heights()
    paint(h, 2.0, 2.6, 1.2, 1.8, 1.0)  # a pillar
    paint(h, 0.8, 1.2, 0.2, 0.6, 0.3)  # a step
    tile = solved_tile(h, goal_xy=(3.5, 2.7), chain=[(0.5, 1.5), (1.5, 2.6), (3.5, 2.7)], seed=3)
    env = make_env([tile], num_envs=2, goal_height_range=(0.5, 0.8))
    records: list[dict] = []
    render, entry = env.rig.render, cam_mod.sphere_entry

    def spy_entry(*args):
        t = entry(*args)
        records[-1]["t_goal"] = t
        return t

    def spy_render(backend, scene, tile_idx, origin, rotation, goals, generator, **kw):
        records.append(dict(origin=origin.clone(), rotation=rotation.clone()))
        records[-1]["frame"] = render(backend, scene, tile_idx, origin, rotation, goals, generator, **kw)
        return records[-1]["frame"]

    steps = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cam_mod, "sphere_entry", spy_entry)
        mp.setattr(env.rig, "render", spy_render)
        obs = env.reset()
        steps.append(dict(records[-1], xy=env.xy.clone(), yaw=env.yaw.clone(), z=env.z.clone(), obs=obs))
        set_pose(env, [[0.8, 2.4], [1.0, 2.0]], [0.15, 0.3])  # towards the goal, which comes into view
        g = torch.Generator().manual_seed(0)
        for _ in range(12):
            a = torch.tensor([[0.5, 0.0, 0.0, 0.8], [0.5, -0.2, -0.3, 0.8]]) + 0.3 * torch.randn(
                2, 4, generator=g
            )
            obs, _, _, _, info = env.step(a)
            assert not info["done"].any()  # no in-place reset: one render per step
            steps.append(dict(records[-1], xy=env.xy.clone(), yaw=env.yaw.clone(), z=env.z.clone(), obs=obs))
    assert len(records) == len(steps)
    return env, steps


def _images(env, step, kind: str, miss: float):
    """Depth and goal images (N, H, W) of one recorded frame, as a camera would give them."""
    f, cam = step["frame"], env.cfg.camera
    n = f.zdepth.shape[0]
    z = torch.where(torch.isfinite(f.zdepth), f.zdepth, miss)  # no return: +inf, NaN or 0
    t_goal = torch.where(f.goal_mask, step["t_goal"], float("nan"))
    if kind == "ray":
        depth, goal_depth = z / env.rig.cos, t_goal  # z_noisy / cos: the rig's range, bit for bit
    else:
        depth, goal_depth = z, t_goal * env.rig.cos
    shape = (n, cam.height, cam.width)
    return depth.reshape(shape), f.goal_mask.reshape(shape), goal_depth.reshape(shape)


@pytest.mark.parametrize(
    ("kind", "miss", "as_numpy"), [("axis", math.inf, False), ("axis", math.nan, True), ("ray", 0.0, False)]
)
def test_maps_equal_the_environment_step_by_step(recording, kind, miss, as_numpy):
    env, steps = recording
    mapper = BeliefMapper(env.cfg.camera, depth_kind=kind, backend="numpy")
    seen_goal = False
    for k, s in enumerate(steps):
        depth, goal_mask, goal_depth = _images(env, s, kind, miss)
        args = [depth, s["origin"], s["rotation"]]
        kw = dict(
            body_xy=s["xy"], body_yaw=s["yaw"], foot_z=s["z"], goal_mask=goal_mask, goal_depth=goal_depth
        )
        if as_numpy:  # a robot log: NumPy in (float64 poses)
            args = [a.numpy() for a in args[:1]] + [a.double().numpy() for a in args[1:]]
            kw = {k_: v.numpy() for k_, v in kw.items()}
        out = mapper.update(*args, **kw)
        for key in KEYS:
            want = s["obs"][key]
            assert out[key].shape == want.shape == (2, 5, 32, 32) and out[key].dtype == torch.float32
            err = float((out[key] - want).abs().max())
            assert err <= TOL, f"step {k} {key}: max |Δ| = {err}"
        seen_goal |= bool(s["obs"]["bm_fine"][:, 3].sum() > 0)
    assert seen_goal  # the goal channel was exercised
    assert float(steps[-1]["obs"]["bm_coarse"][:, 2].sum()) > 1000  # and terrain evidence was


def test_unbatched_frames_give_one_environment_maps(recording):
    env, steps = recording
    mapper = BeliefMapper(PinholeCamera.from_intrinsics(env.cfg.camera))
    for s in steps:
        depth, goal_mask, goal_depth = _images(env, s, "axis", math.inf)
        out = mapper.update(
            depth[1],
            s["origin"][1],
            s["rotation"][1],
            body_xy=s["xy"][1],
            body_yaw=float(s["yaw"][1]),
            foot_z=float(s["z"][1]),
            goal_mask=goal_mask[1],
            goal_depth=goal_depth[1],
        )
        for key in KEYS:
            assert out[key].shape == (5, 32, 32)
            assert float((out[key] - s["obs"][key][1]).abs().max()) <= TOL
    assert mapper.num_envs == 1
    view = mapper.view(body_xy=steps[-1]["xy"][1], body_yaw=steps[-1]["yaw"][1], foot_z=steps[-1]["z"][1])
    assert torch.equal(view["bm_fine"], out["bm_fine"])


def test_reset_starts_fresh_and_a_mask_restarts_only_its_rows(recording):
    env, steps = recording
    frames = [(_images(env, s, "axis", math.inf), s) for s in steps[:4]]

    def feed(mapper, items, rows=slice(None)):
        out = None
        for (depth, gm, gd), s in items:
            out = mapper.update(
                depth[rows],
                s["origin"][rows],
                s["rotation"][rows],
                body_xy=s["xy"][rows],
                body_yaw=s["yaw"][rows],
                foot_z=s["z"][rows],
                goal_mask=gm[rows],
                goal_depth=gd[rows],
            )
        return out

    fresh = feed(BeliefMapper(env.cfg.camera), frames[2:])
    m = BeliefMapper(env.cfg.camera)
    feed(m, frames[:2])
    m.reset()
    again = feed(m, frames[2:])
    for key in KEYS:
        assert torch.equal(again[key], fresh[key])
    m = BeliefMapper(env.cfg.camera)
    feed(m, frames[:2])
    m.reset(np.array([False, True]))
    part = feed(m, frames[2:])
    for key in KEYS:
        assert torch.equal(part[key][1], fresh[key][1])  # restarted at frame 2
        assert float((part[key][0] - steps[3]["obs"][key][0]).abs().max()) <= TOL  # kept its history
        assert not torch.equal(part[key][0], fresh[key][0])


def test_simulator_rays_and_pixel_convention():
    for intr in (D435, Intrinsics(width=40, height=24), Intrinsics(width=7, height=5)):
        assert np.array_equal(PinholeCamera.from_intrinsics(intr).directions(), intr.directions())
    cam = PinholeCamera(fx=50.0, fy=40.0, cx=10.0, cy=6.0, width=21, height=13)
    depth = np.full((13, 21), np.nan, np.float32)
    depth[2, 15] = 2.0  # one return, z-depth 2 m: 5 px right of and 4 px above the principal point
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # looking along world +y
    pts = BeliefMapper(cam).points(depth, [1.0, 2.0, 0.5], rot)
    assert int(pts["point_mask"].sum()) == 1 and not pts["goal_mask"].any()
    p = pts["points"][0, 2 * 21 + 15].double().numpy()
    cam_vec = 2.0 * np.array([1.0, -(15 - 10) / 50.0, -(2 - 6) / 40.0])  # forward, left, up
    np.testing.assert_allclose(p, np.array([1.0, 2.0, 0.5]) + rot @ cam_vec, rtol=0, atol=2e-6)
    ray = BeliefMapper(cam, depth_kind="ray").points(depth, [0.0, 0.0, 0.0], np.eye(3))
    assert abs(float(torch.linalg.norm(ray["points"][0, 2 * 21 + 15])) - 2.0) < 1e-6


def test_optical_frame_rotation():
    # An optical camera (x right, y down, z forward) looking along world +x is the identity camera.
    r_opt = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    assert np.array_equal(rotation_from_optical(r_opt), np.eye(3))
    assert np.array_equal(OPTICAL_TO_CAMERA @ np.array([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0])  # z_opt → forward
    assert rotation_from_optical(np.stack([r_opt, r_opt])).shape == (2, 3, 3)


def test_goal_pixels_without_goal_depth_and_max_range():
    cam = PinholeCamera(fx=10.0, fy=10.0, cx=1.5, cy=1.5, width=4, height=4)
    rot = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # looking straight down
    depth = np.full((4, 4), 0.4, np.float32)
    depth[0, 0] = 20.0
    goal = np.zeros((4, 4), bool)
    goal[3, 3] = True
    pts = BeliefMapper(cam, max_range=10.0).points(depth, [1.0, 1.0, 0.4], rot, goal_mask=goal)
    mask, gmask = pts["point_mask"][0].reshape(4, 4), pts["goal_mask"][0].reshape(4, 4)
    assert not mask[0, 0] and not mask[3, 3] and int(mask.sum()) == 14  # far return and goal pixel dropped
    assert gmask[3, 3] and int(gmask.sum()) == 1
    np.testing.assert_allclose(pts["goal_points"][0, 15, 2].item(), 0.0, atol=1e-6)  # on the ground
    out = BeliefMapper(cam, max_range=10.0).update(
        depth, [1.0, 1.0, 0.4], rot, body_xy=[1.0, 1.0], body_yaw=0.0, foot_z=0.0, goal_mask=goal
    )
    assert float(out["bm_fine"][3].sum()) == 1.0 and float(out["bm_fine"][2].sum()) == 14.0


def test_any_backend_by_name_or_instance():
    be = leap.get_backend("numpy")
    assert BeliefMapper(D435, backend=be).backend is be
    assert BeliefMapper(D435).backend is leap.get_backend()


CAM = PinholeCamera(fx=10.0, fy=10.0, cx=1.5, cy=1.0, width=4, height=3)
GOOD = dict(depth=np.ones((3, 4), np.float32), position=np.zeros(3), rotation=np.eye(3))
POSE = dict(body_xy=np.zeros(2), body_yaw=0.0, foot_z=0.0)


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        (dict(depth=np.ones((4, 3), np.float32)), ValueError, r"depth must have shape \(H, W\) = \(3, 4\)"),
        (dict(depth=np.ones((1, 2, 3, 4), np.float32)), ValueError, "depth must have shape"),
        (dict(depth=np.ones((3, 4), np.uint16)), TypeError, "depth must be floating point.*depth_scale"),
        (dict(depth=-np.ones((3, 4), np.float32)), ValueError, "depth must be ≥ 0"),
        (dict(depth=[[1.0] * 4] * 3), TypeError, "depth must be numpy.ndarray or torch.Tensor"),
        (dict(position=np.zeros(2)), ValueError, r"position must have shape \(3,\) \(one frame\)"),
        (dict(position=np.array([0.0, np.nan, 0.0])), ValueError, "position must be finite"),
        (dict(rotation=2 * np.eye(3)), ValueError, "rotation must be orthonormal"),
        (dict(rotation=np.diag([1.0, 1.0, -1.0])), ValueError, "rotation must be a proper rotation"),
        (dict(rotation=np.eye(4)), ValueError, r"rotation must have shape \(3, 3\)"),
        (dict(goal_mask=np.ones((3, 4), np.float32)), TypeError, "goal_mask must be a bool image"),
        (dict(goal_mask=np.ones((3, 3), bool)), ValueError, "goal_mask must have the shape of depth"),
        (dict(goal_depth=np.ones((3, 4), np.float32)), ValueError, "goal_depth needs goal_mask"),
        (
            dict(goal_mask=np.ones((3, 4), bool), goal_depth=np.ones((2, 4), np.float32)),
            ValueError,
            "goal_depth must have the shape of depth",
        ),
        (dict(body_xy=np.zeros(3)), ValueError, r"body_xy must have shape \(2,\)"),
        (dict(body_yaw=np.zeros(2)), ValueError, r"body_yaw must have shape \(\) \(a scalar"),
        (dict(foot_z=math.inf), ValueError, "foot_z must be finite"),
        (dict(foot_z="0"), TypeError, "foot_z must be a number"),
    ],
)
def test_bad_frames_name_the_argument(change, error, match):
    kw = {**GOOD, **POSE, **change}
    with pytest.raises(error, match=match):
        BeliefMapper(CAM).update(kw.pop("depth"), kw.pop("position"), kw.pop("rotation"), **kw)


def test_bad_batches_name_the_argument():
    m = BeliefMapper(CAM)
    batch = np.ones((2, 3, 4), np.float32)
    with pytest.raises(ValueError, match=r"body_yaw must have shape \(2,\) \(one per frame of the batch\)"):
        m.update(
            batch,
            np.zeros((2, 3)),
            np.stack([np.eye(3)] * 2),
            body_xy=np.zeros((2, 2)),
            body_yaw=0.0,
            foot_z=np.zeros(2),
        )
    with pytest.raises(ValueError, match=r"rotation must have shape \(2, 3, 3\)"):
        m.update(
            batch,
            np.zeros((2, 3)),
            np.eye(3),
            body_xy=np.zeros((2, 2)),
            body_yaw=np.zeros(2),
            foot_z=np.zeros(2),
        )
    m.update(
        batch,
        np.zeros((2, 3)),
        np.stack([np.eye(3)] * 2),
        body_xy=np.zeros((2, 2)),
        body_yaw=np.zeros(2),
        foot_z=np.zeros(2),
    )
    with pytest.raises(ValueError, match=r"batch of the frames so far .*B = 2.*call reset\(\)"):
        m.update(**GOOD, **POSE)
    with pytest.raises(ValueError, match=r"mask must be a bool array of shape \(2,\)"):
        m.reset(np.ones(3, bool))
    m.reset()
    assert m.num_envs is None
    m.update(**GOOD, **POSE)  # after reset() another batch is fine
    with pytest.raises(RuntimeError, match="call update"):
        BeliefMapper(CAM).view(**POSE)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(camera="d435"), TypeError, "camera must be a leap.belief.PinholeCamera"),
        (dict(depth_kind="z"), ValueError, "depth_kind must be one of 'axis', 'ray'"),
        (dict(max_range=0.0), ValueError, "max_range must be None or a finite number > 0"),
        (dict(backend="nope"), Exception, "nope"),
    ],
)
def test_bad_mapper_arguments(kwargs, error, match):
    kwargs = {"camera": CAM, **kwargs}
    with pytest.raises(error, match=match):
        BeliefMapper(kwargs.pop("camera"), **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(fx=0.0), ValueError, "fx must be a finite number > 0"),
        (dict(cy=math.nan), ValueError, "cy must be a finite number"),
        (dict(width=0), ValueError, "width must be an integer ≥ 1"),
        (dict(height=2.0), ValueError, "height must be an integer ≥ 1"),
        (dict(fy="1"), TypeError, "fy must be a real number"),
    ],
)
def test_bad_intrinsics(kwargs, error, match):
    with pytest.raises(error, match=match):
        PinholeCamera(**{**dict(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=2, height=2), **kwargs})


def test_closed_loop_example_runs_and_writes_its_figure(tmp_path):
    """examples/closed_loop_from_frames.py, as tests/test_examples.py runs the tutorial's scripts."""
    import os
    import subprocess

    script = Path(__file__).parents[1] / "examples" / "closed_loop_from_frames.py"
    out = tmp_path / "closed_loop.png"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
        "LEAP_CACHE_DIR": str(tmp_path / "cache"),
    }
    env.pop("LEAP_BACKEND", None)
    res = subprocess.run(
        [sys.executable, str(script), "--small", "--steps", "3", "--out", str(out)],
        cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.count("raw action") == 3 and f"wrote {out}" in res.stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
