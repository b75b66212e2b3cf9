"""Training resume round trip (atomic checkpoints), the environment's step contract, and the CLI."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from leap.go2.cli import main
from leap.go2.env import ACTOR_OBS_DIM, CRITIC_OBS_DIM, EnvConfig, LocoEnv
from leap.go2.evaluate import evaluate, load_policy
from leap.go2.terrain import KINDS, TerrainConfig
from leap.go2.train import preset, train
from leap.learn.checkpoint import load_checkpoint

TINY_TERRAIN = TerrainConfig(levels=1, patch=4.0, resolution=0.1)


def test_env_step_contract():
    """Observations (N, 66)/(N, 190); bad actions are rejected; a tipped-over robot is a fall and is reset."""
    env = LocoEnv(EnvConfig(num_envs=2, nthread=0, terrain=TINY_TERRAIN))
    assert env.obs.shape == (2, ACTOR_OBS_DIM) and env.critic_obs.shape == (2, CRITIC_OBS_DIM)
    with pytest.raises(ValueError, match="action"):
        env.step(torch.zeros(2, 11))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros((2, 12)))  # a tensor, not an array
    q = env.sim.qpos.copy()
    q[1, 3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    env.sim.set_state(np.array([1]), q[1:], np.zeros((1, 18)))
    obs, cobs, reward, done, info = env.step(torch.zeros(2, 12))
    assert info["fall"].tolist() == [False, True] and done[1]
    assert reward[1] < reward[0]
    assert env.step_count[1] == 0  # reset
    assert torch.isfinite(obs).all() and torch.isfinite(cobs).all()
    env.close()


def test_resume_round_trip(tmp_path):
    """1 iteration + resume to 2 continues the counters and starts from the saved weights."""
    cfg = dataclasses.replace(preset("smoke"), out=str(tmp_path / "run"))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain=TINY_TERRAIN))
    rec1 = train(cfg)
    ckpt1 = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert rec1["iteration"] == 1 and ckpt1["iteration"] == 1 and ckpt1["total_steps"] == 4 * 8
    rec2 = train(dataclasses.replace(cfg, iterations=2))
    ckpt2 = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert rec2["iteration"] == 2 and ckpt2["total_steps"] == 2 * 4 * 8
    lines = (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == [1, 2]
    # one env per kind (smoke: 4 envs, fixed kinds): the per-kind rows are logged beside the mean
    first = json.loads(lines[0])
    assert [first[f"level/{k}"] for k in KINDS] == [float(x) for x in ckpt1["levels"]]
    # the second run's weights moved away from the first checkpoint's (it trained), from that start
    w1 = ckpt1["policy"]["actor.net.0.weight"]
    w2 = ckpt2["policy"]["actor.net.0.weight"]
    assert w1.shape == w2.shape and not torch.equal(w1, w2)
    assert (w2 - w1).abs().max() < 0.1
    actor, meta = load_policy(tmp_path / "run" / "policy.pt")
    assert meta["record"]["iteration"] == 2
    assert actor(torch.zeros(1, ACTOR_OBS_DIM)).shape == (1, 12)
    # The training checkpoint loads as the same actor (eval-loco --policy <out>/checkpoint.pt).
    from_ckpt, meta_ckpt = load_policy(tmp_path / "run" / "checkpoint.pt")
    assert meta_ckpt["record"] == {"iteration": 2, "total_steps": 2 * 4 * 8}
    assert meta_ckpt["hidden"] == meta["hidden"] and meta_ckpt["action_scale"] == meta["action_scale"]
    x = torch.randn(5, ACTOR_OBS_DIM)
    assert torch.equal(from_ckpt(x), actor(x))
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="neither"):
        load_policy(tmp_path / "other.pt")


def test_training_repeats_itself_whatever_the_global_rng_held(tmp_path):
    """Two runs of one config are identical, whatever torch's global generator held before: the
    policy's initial weights and the action samples both come from ``cfg.seed``."""
    cfg = dataclasses.replace(preset("smoke"), iterations=2)
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain=TINY_TERRAIN))
    logs, weights = [], []
    for k, noise in enumerate((123, 456)):
        torch.manual_seed(noise)
        train(dataclasses.replace(cfg, out=str(tmp_path / f"run{k}")))
        lines = (tmp_path / f"run{k}" / "train_log.jsonl").read_text().splitlines()
        logs.append(
            [{x: v for x, v in json.loads(line).items() if x not in ("wall_s", "iter_s")} for line in lines]
        )
        weights.append(load_checkpoint(tmp_path / f"run{k}" / "checkpoint.pt")["policy"])
    assert logs[0] == logs[1]
    assert all(torch.equal(weights[0][name], weights[1][name]) for name in weights[0])


def test_time_budget_counts_setup(tmp_path, monkeypatch):
    """The budget runs from the call, setup included: a budget the environment build alone exceeds
    trains no iteration, and the run still leaves a resumable checkpoint."""
    import time

    import leap.go2.train as loco_train

    slow_env = loco_train.LocoEnv

    def build(*a, **k):
        time.sleep(0.3)  # a slow setup (kernel compile on a fresh GPU machine)
        return slow_env(*a, **k)

    monkeypatch.setattr(loco_train, "LocoEnv", build)
    cfg = dataclasses.replace(preset("smoke"), out=str(tmp_path / "run"), iterations=3, time_budget_s=0.2)
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain=TINY_TERRAIN))
    train(cfg)
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["iteration"] == 0
    assert train(dataclasses.replace(cfg, time_budget_s=math.inf))["iteration"] == 3


def test_resume_says_when_the_kind_assignment_changes(tmp_path, capsys):
    """A run trained with mixed kinds and resumed with fixed kinds (the default) says so."""
    cfg = dataclasses.replace(preset("smoke"), out=str(tmp_path / "run"))
    mixed = dataclasses.replace(cfg.env, terrain=TINY_TERRAIN, fixed_kinds=False)
    train(dataclasses.replace(cfg, env=mixed))
    capsys.readouterr()
    train(dataclasses.replace(cfg, iterations=2, env=dataclasses.replace(mixed, fixed_kinds=True)))
    assert "trained with fixed_kinds=False under fixed_kinds=True" in capsys.readouterr().out
    train(dataclasses.replace(cfg, iterations=3, env=dataclasses.replace(mixed, fixed_kinds=True)))
    assert "fixed_kinds" not in capsys.readouterr().out  # the checkpoint now records True


def test_resume_after_a_kill_logs_each_iteration_once(tmp_path, capsys):
    """A run killed after logging iteration 2 but before checkpointing it resumes from iteration 1; the
    repeated iteration replaces the lost one in train_log.jsonl instead of appearing twice."""
    import shutil

    cfg = dataclasses.replace(preset("smoke"), out=str(tmp_path / "run"))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain=TINY_TERRAIN))
    run = tmp_path / "run"
    train(cfg)
    shutil.copy(run / "checkpoint.pt", tmp_path / "at1.pt")
    train(dataclasses.replace(cfg, iterations=2))
    shutil.copy(tmp_path / "at1.pt", run / "checkpoint.pt")  # the kill: iteration 2 logged, not saved
    capsys.readouterr()
    rec = train(dataclasses.replace(cfg, iterations=2))
    assert "dropped 1 lines" in capsys.readouterr().out
    lines = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == [1, 2]
    assert lines[1] == json.loads(json.dumps(rec))  # the resumed run's own record


def test_cli_help(capsys):
    """`leap-go2 --help` lists both subcommands."""
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "train-loco" in out and "eval-loco" in out and "compare-loco" in out


def test_cli_tiny_train_and_eval(tmp_path, capsys):
    """`train-loco --preset smoke` (1 iteration) writes a policy; a tiny evaluation of it writes eval.json."""
    main(["train-loco", "--preset", "smoke", "--out", str(tmp_path / "run")])
    assert (tmp_path / "run" / "policy.pt").is_file()
    rec = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rec["iteration"] == 1
    res = evaluate(
        tmp_path / "run" / "policy.pt",
        episodes=1,
        duration_s=1.2,
        out=tmp_path / "eval",
        commands=((0.5, 0.0),),
        courses=("steps",),
        course_difficulties=(0.0,),
        render=False,
    )
    saved = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert saved["flat_tracking"][0]["command"] == [0.5, 0.0]
    assert set(saved["courses"]) == {"steps"} and 0.0 <= res["courses"]["steps"]["success_rate"] <= 1.0
    assert res["courses"]["steps"]["v_err"] >= 0.0
    (row,) = saved["course_sweep"]
    assert row["kind"] == "steps" and row["difficulty"] == 0.0 and 0.0 <= row["fall_rate"] <= 1.0
    with pytest.raises(ValueError, match="course_difficulties"):
        evaluate(tmp_path / "run" / "policy.pt", out=tmp_path / "e2", course_difficulties=(1.5,))


def test_eval_cli_smoke(tmp_path, capsys):
    """`eval-loco --help` works; a missing policy file, a course difficulty outside [0, 1] and a negative
    entropy bonus exit with status 2 and one line naming the problem, and write nothing."""
    with pytest.raises(SystemExit):
        main(["eval-loco", "--help"])
    assert "--episodes" in capsys.readouterr().out
    for argv, needle in (
        (["eval-loco", "--policy", str(tmp_path / "nope.pt")], "policy"),
        (["eval-loco", "--course-difficulties", "0.5", "1.5"], "course_difficulties"),
        (["eval-loco", "--episodes", "0"], "episodes"),
        (["eval-loco", "--courses", "pits", "--duration-s", "0.5"], "duration_s"),
        (["train-loco", "--preset", "smoke", "--entropy-coef", "-1"], "--entropy-coef"),
        (["train-loco", "--preset", "smoke", "--num-envs", "-3"], "num_envs"),
        *([(["train-loco", "--preset", "gpu"], "needs CUDA")] if not torch.cuda.is_available() else []),
    ):
        with pytest.raises(SystemExit) as e:
            main([*argv, "--out", str(tmp_path / "out")])
        assert e.value.code == 2, argv
        err = capsys.readouterr().err
        assert err.startswith(f"leap-go2 {argv[0]}: error:") and needle in err, err
        assert not (tmp_path / "out").exists()


def test_comparison_table_rows_and_columns():
    """One row per policy; the courses proper and the sweep merge per kind in difficulty order; a
    missing test reads as a dash."""
    from leap.go2.evaluate import comparison_table

    def result(pits_sweep, back_err, steps=None):
        return {
            "training_record": {} if steps is None else {"total_steps": steps},
            "mean_v_err": 0.034,
            "mean_yaw_rate_err": 0.0336,
            "flat_fall_rate": 0.0,
            "flat_tracking": [
                {"command": [0.0, 1.5], "v_err": 0.02, "yaw_rate_err": 0.047},
                *(
                    []
                    if back_err is None
                    else [{"command": [-0.3, 0.0], "v_err": back_err, "yaw_rate_err": 0.0}]
                ),
            ],
            "course_difficulty": 0.5,
            "courses": {"pits": {"success_rate": 0.0}},
            "course_sweep": [{"kind": "pits", "difficulty": d, "success_rate": v} for d, v in pits_sweep],
        }

    table = comparison_table(
        [("new", result([(0.0, 1.0), (1.0, 0.0)], 0.081, 147_161_088)), ("old", result([(0.0, 0.5)], None))]
    )
    rows = [line for line in table.splitlines() if line.startswith("| ")]
    assert rows[0].split(" | ")[-1] == "pits at 0 / 0.5 / 1 |"
    assert rows[1] == "| new | 147.2 M | 0.034 | 0.034 | 0.05 | 0.08 | 0 % | 1 of 3 | 100 / 0 / 0 |"
    assert rows[2] == "| old | — | 0.034 | 0.034 | 0.05 | — | 0 % | 1 of 2 | 50 / 0 / — |"
    with pytest.raises(ValueError, match="results"):
        comparison_table([])


def test_compare_loco_cli(tmp_path, capsys):
    """`compare-loco A B` evaluates both on the same tests, writes each eval.json and comparison.md;
    a missing file among them stops the run before any simulation, naming it."""
    main(["train-loco", "--preset", "smoke", "--out", str(tmp_path / "run")])
    policy = str(tmp_path / "run" / "policy.pt")
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["compare-loco", policy, str(tmp_path / "nope.pt"), "--out", str(tmp_path / "cmp")])
    assert e.value.code == 2 and "nope.pt" in capsys.readouterr().err
    assert not (tmp_path / "cmp").exists()
    argv = ["--episodes", "1", "--duration-s", "1.2", "--courses", "steps", "--course-difficulties", "0"]
    main(
        [
            "compare-loco",
            policy,
            str(tmp_path / "run" / "checkpoint.pt"),
            *argv,
            "--out",
            str(tmp_path / "cmp"),
        ]
    )
    table = (tmp_path / "cmp" / "comparison.md").read_text()
    assert capsys.readouterr().out == table
    rows = [line for line in table.splitlines() if line.startswith("| run/")]
    assert [r.split(" | ")[0] for r in rows] == ["| run/policy", "| run/checkpoint"]
    assert rows[0].split(" | ")[2:] == rows[1].split(" | ")[2:]  # the same actor, the same tests
    assert (tmp_path / "cmp" / "0_policy" / "eval.json").is_file()
    assert (tmp_path / "cmp" / "1_checkpoint" / "eval.json").is_file()


def test_training_summary(tmp_path):
    """Means over the first/last windows of a hand-written two-line log."""
    from leap.go2.train import training_summary

    rec = {
        "mean_step_reward": 0.0,
        "track_err_v": 1.0,
        "track_err_yaw_rate": 2.0,
        "falls_per_step": 0.5,
        "mean_level": 0.0,
    }
    log = tmp_path / "log.jsonl"
    log.write_text(
        json.dumps({**rec, "iteration": 1, "total_steps": 10, "wall_s": 1.0})
        + "\n"
        + json.dumps({**rec, "track_err_v": 3.0, "iteration": 2, "total_steps": 20, "wall_s": 2.0})
        + "\n"
    )
    s = training_summary(log, last=1)
    assert s["iterations"] == 2 and s["total_steps"] == 20
    assert s["first"]["track_err_v"] == 1.0 and s["last"]["track_err_v"] == 3.0
    s2 = training_summary(log, last=2)
    assert s2["last"]["track_err_v"] == 2.0


def test_packaged_policy_loads_with_record():
    """The checked-in π_loco loads, maps a 66-d observation to 12 joint offsets, and carries its record."""
    import importlib.resources as ir

    actor, meta = load_policy()
    assert meta["obs_dim"] == ACTOR_OBS_DIM and meta["act_dim"] == 12
    assert actor(torch.zeros(2, ACTOR_OBS_DIM)).shape == (2, 12)
    assert meta["record"]["total_steps"] > 0
    summary = json.loads((ir.files("leap.go2") / "data" / "pi_loco_record.json").read_text())
    assert summary["training"]["total_steps"] == meta["record"]["total_steps"]
    assert set(summary["evaluation"]["courses"]) == {"pits", "planks", "steps"}


def test_gait_drawing_falls_back_to_a_trajectory_plot(tmp_path):
    """Without a renderable model the gait strip is a matplotlib plot of the simulated states."""
    from leap.go2.evaluate import draw_gait

    t = 10
    traj = {
        "base": np.c_[np.arange(t) * 0.05, np.zeros(t), np.full(t, 0.3)],
        "feet": np.zeros((t, 4, 3)),
        "contact": np.ones((t, 4), bool),
        "qpos": np.zeros((t, 19)),
    }
    assert draw_gait({"traj": traj, "dt": 0.02, "model": None}, tmp_path / "g.png") == "trajectory-plot"
    assert (tmp_path / "g.png").stat().st_size > 0


def test_gpu_preset_trains_on_cuda_and_refuses_without_it(tmp_path):
    """The gpu preset puts policy and update on CUDA; without CUDA, train() names the device argument."""
    cfg = preset("gpu")
    assert cfg.device == "cuda" and cfg.env.device.startswith("warp:cuda")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    small = dataclasses.replace(
        preset("smoke", out=str(tmp_path / "run")),
        device="cuda",
        env=dataclasses.replace(preset("smoke").env, terrain=TINY_TERRAIN),
    )
    with pytest.raises(ValueError, match="device='cuda'"):
        train(small)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_env_config_rejects_inverted_randomisation_ranges():
    """A domain-randomisation range with lo > hi is refused, naming the field."""
    with pytest.raises(ValueError, match="friction_range"):
        EnvConfig(friction_range=(1.0, 0.5))
    with pytest.raises(ValueError, match="motor_strength_range"):
        EnvConfig(motor_strength_range=(1.1, 0.9))


def test_cli_entropy_override_reaches_the_run(tmp_path, capsys):
    """`train-loco --entropy-coef 0` trains with that bonus (saved in the checkpoint's config); < 0 is
    refused (test_eval_cli_smoke)."""
    main(["train-loco", "--preset", "smoke", "--entropy-coef", "0", "--out", str(tmp_path / "run")])
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ckpt["config"]["ppo"]["entropy_coef"] == 0.0
    assert preset("smoke").ppo.entropy_coef == 0.01


def test_episode_that_leaves_the_map_ends_where_it_left():
    """The shipped π_loco walks off a 6 m flat patch (edge band at x = 2.5 m) in ≈ 3 s: a 4 s run
    reports the exit point, not a position of the respawned robot walking again from the centre."""
    from leap.go2.evaluate import run_episodes
    from leap.go2.terrain import single_patch

    actor, _ = load_policy()
    r = run_episodes(actor, single_patch("flat", 0.0), (1.0, 0.0), episodes=1, duration_s=4.0)
    assert not r["fell"][0]
    assert r["final_xy"][0, 0] >= 2.4, r["final_xy"]
    assert 0.0 <= r["v_err"][0] < 0.5


def test_shipped_policy_episodes_keep_their_numbers():
    """The shipped π_loco's evaluation episodes (flat ground at (1.0, 0.3); the 0.25 steps course at
    (0.8, 0)) give the numbers the NumPy environment gave before LocoEnv became one torch environment
    (float64 on CpuSim): tracking errors, final position and lowest base height, to 1e−9."""
    from leap.go2.evaluate import flat_field, run_episodes
    from leap.go2.terrain import single_patch

    actor, _ = load_policy()
    for field, command, want in (
        (
            flat_field(),
            (1.0, 0.3),
            (
                0.02007230335521427,
                0.02777231972980741,
                1.6933606539908668,
                0.5317432678844408,
                -0.023503877787829752,
            ),
        ),
        (
            single_patch("steps", 0.25),
            (0.8, 0.0),
            (
                0.06447627119985022,
                0.06712190809039756,
                1.543145756926047,
                -0.05612960493469878,
                -0.02673726977942375,
            ),
        ),
    ):
        r = run_episodes(actor, field, command, episodes=1, duration_s=2.0, seed=1)
        got = (r["v_err"][0], r["w_err"][0], *r["final_xy"][0], r["min_dz"][0])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert not r["fell"][0]
