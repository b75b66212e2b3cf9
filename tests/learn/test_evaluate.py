"""Tests of ``leap-eval`` (``leap.learn.evaluate`` and ``leap.learn.figures``) on tiny sizes."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from leap import constants as C
from leap.camera import Intrinsics
from leap.learn import evaluate as ev
from leap.learn.env import TilePool, Variant, cpu_test_config
from leap.learn.evaluate.protocol import _rows

TINY = dict(
    families=("decoys", "bridges"),
    layouts=2,
    episodes=2,
    difficulty=0.1,
    robustness=(0.1, 0.2),
    robustness_layouts=1,
    robustness_episodes=1,
    rollout_episodes=2,
    batch_size=4,
    backend="numpy",
)


# one torch thread; held-out tiles solved once into a private cache for this module (conftest.py)
pytestmark = pytest.mark.usefixtures("single_thread", "heldout_tile_cache")


def _episode(method, seed, family, success=False, fall=False, timeout=False, out=False, steps=10):
    return {
        "method": method,
        "seed": seed,
        "family": family,
        "layout": C.HELDOUT_SEED_OFFSET,
        "episode": 0,
        "difficulty": 1.0,
        "success": success,
        "fall": fall,
        "timeout": timeout,
        "out_of_tile": out,
        "steps": steps,
        "time_to_goal": steps * C.DT if success else None,
    }


# -- held-out layouts ---------------------------------------------------------------------------
def test_heldout_seeds_are_disjoint_from_training():
    """The 100 held-out layouts per family never touch TRAIN_SEEDS, and overlaps are refused."""
    seeds = ev.heldout_seeds(100)
    assert seeds[0] == C.HELDOUT_SEED_OFFSET and len(set(seeds)) == 100
    assert not set(seeds) & set(C.TRAIN_SEEDS)
    ev.check_heldout(seeds)
    with pytest.raises(ValueError, match="training seeds"):
        ev.check_heldout([3, C.HELDOUT_SEED_OFFSET])
    with pytest.raises(ValueError, match="count"):
        ev.heldout_seeds(0)


def test_loaded_tiles_are_the_heldout_layouts():
    """load_heldout_tiles returns family-major tiles whose seeds are the held-out seeds."""
    tiles = ev.load_heldout_tiles(("decoys", "bridges"), 2, resolution=0.1)
    assert [(t.tile.family, t.tile.seed) for t in tiles] == [
        ("decoys", C.HELDOUT_SEED_OFFSET),
        ("decoys", C.HELDOUT_SEED_OFFSET + 1),
        ("bridges", C.HELDOUT_SEED_OFFSET),
        ("bridges", C.HELDOUT_SEED_OFFSET + 1),
    ]


def test_evaluate_refuses_a_run_trained_on_the_eval_layouts():
    """A run whose training tiles include a held-out seed is refused before any episode runs."""
    run = replace(
        ev.planner_runs(["passive"], [0], camera=(8, 6))[0], training_seeds=(C.HELDOUT_SEED_OFFSET,)
    )
    with pytest.raises(ValueError, match="disjoint"):
        ev.evaluate([run], ev.EvalConfig(**TINY))


# -- pinned environment -------------------------------------------------------------------------
def test_pinned_env_keeps_each_row_on_its_tile():
    """Every episode of row i plays tile pinned[i], across in-place resets; end_xy is the final pose."""
    tiles = ev.load_heldout_tiles(("decoys",), 2, resolution=0.1)
    pool = TilePool.from_tiles(tiles, backend="numpy")
    cfg = cpu_test_config(
        num_envs=3, camera=Intrinsics(width=8, height=6), initial_difficulty=0.05, curriculum_step=0.0
    )
    pinned = torch.tensor([1, 0, 1])
    env = ev.PinnedNavEnv(cfg, pool, pinned=pinned, seed=0)
    env.reset()
    assert torch.equal(env.tile, pinned)
    assert torch.allclose(env.xy[0], pool.chain_point(torch.tensor([1]), torch.tensor([0.05]))[0])
    resets = 0
    for _ in range(30):
        before = env.xy.clone()
        _, _, _, _, info = env.step(torch.zeros(3, 4))
        assert torch.equal(env.tile, pinned)
        if bool(info["done"].any()):
            resets += 1
            j = int(info["done"].nonzero()[0, 0])
            assert float((env.end_xy[j] - before[j]).norm()) < 0.2  # one step from the previous pose
    assert resets > 0
    with pytest.raises(ValueError, match="pinned"):
        ev.PinnedNavEnv(cfg, pool, pinned=torch.tensor([0, 2, 0]))


# -- statistics (hand-computed goldens) ---------------------------------------------------------
def test_summarize_hand_computed():
    """Per-seed family rates, their mean, mean ± population std over seeds, and failure rates.

    Seed 0: decoys 1/2, bridges 2/2 → mean 75 %; seed 1: decoys 0/2, bridges 1/2 → mean 25 %.
    Over seeds: decoys 25 ± 25, bridges 75 ± 25, mean 50 ± 25. Falls 1/4 and 2/4 → 37.5 ± 12.5.
    Median time to goal over successes: seed 0 times {1.0, 2.0, 3.0} s → 2.0; seed 1 {4.0} → 4.0.
    """
    eps = [
        _episode("active", 0, "decoys", success=True, steps=10),
        _episode("active", 0, "decoys", fall=True, out=True),
        _episode("active", 0, "bridges", success=True, steps=20),
        _episode("active", 0, "bridges", success=True, steps=30),
        _episode("active", 1, "decoys", fall=True),
        _episode("active", 1, "decoys", timeout=True),
        _episode("active", 1, "bridges", success=True, steps=40),
        _episode("active", 1, "bridges", fall=True),
    ]
    s = ev.summarize(eps, ("decoys", "bridges"))["active"]
    assert s["seeds"] == [0, 1] and s["episodes"] == 8
    assert s["success"]["decoys"] == pytest.approx((25.0, 25.0))
    assert s["success"]["bridges"] == pytest.approx((75.0, 25.0))
    assert s["success"]["mean"] == pytest.approx((50.0, 25.0))
    assert s["fall"] == pytest.approx((37.5, 12.5))
    assert s["timeout"] == pytest.approx((12.5, 12.5))
    assert s["out_of_tile"] == pytest.approx((12.5, 12.5))
    assert s["median_time_to_goal"] == pytest.approx((3.0, 1.0))
    assert s["per_seed"][0]["median_time_to_goal"] == pytest.approx(2.0)


def test_table_rows_follow_table_one_order():
    """Rows are passive, sweep, active, gt, then the planner rows; cells read 'mean ± std'."""
    eps = [
        _episode(m, 0, "decoys", success=(m == "gt"))
        for m in ("planner-active", "gt", "active", "passive", "sweep")
    ]
    summary = ev.summarize(eps, ("decoys",))
    assert list(summary) == ["passive", "sweep", "active", "gt", "planner-active"]
    table = ev.markdown_table(summary, ("decoys",))
    lines = [ln for ln in table.splitlines() if ln.startswith("| ")]
    assert lines[1].startswith("| Passive | 0.0 ± 0.0 |")
    assert lines[4].startswith("| GT (oracle) | 100.0 ± 0.0 | 100.0 ± 0.0 |")
    assert "scripted baseline" in lines[5]
    assert "not a LEAP result" in table


def test_summarize_requires_every_family():
    """A row missing a family's episodes is an error, not a silent 0 %."""
    with pytest.raises(ValueError, match="bridges"):
        ev.summarize([_episode("active", 0, "decoys")], ("decoys", "bridges"))


def test_gaze_histogram_bins_and_unit_mass():
    """(0, 0) falls in bin (tilt 12, pan 17); the gimbal limits in the edge bins; density sums to 1."""
    h = ev.GazeHistogram()
    h.add(
        torch.tensor([0.0, -C.PAN_LIMIT, C.PAN_LIMIT, 0.0]),
        torch.tensor([0.0, -C.TILT_LIMIT, C.TILT_LIMIT, 0.0]),
    )
    assert h.counts[12, 17] == 2 and h.counts[0, 0] == 1 and h.counts[-1, -1] == 1
    assert h.density().sum() == pytest.approx(1.0)
    assert h.density()[12, 17] == pytest.approx(0.5)
    assert ev.GazeHistogram().density().sum() == 0.0


def test_config_validation():
    """Bad sizes, families and spawn distances are refused with the argument's name."""
    with pytest.raises(ValueError, match="layouts"):
        ev.EvalConfig(layouts=0)
    with pytest.raises(ValueError, match="families"):
        ev.EvalConfig(families=("moon",))
    with pytest.raises(ValueError, match="spawn distances"):
        ev.EvalConfig(robustness=(1.5,))
    with pytest.raises(ValueError, match="robustness_layouts"):
        ev.EvalConfig(layouts=2, robustness_layouts=3)


# -- the protocols end to end -------------------------------------------------------------------
def test_run_episodes_outcomes_and_cap():
    """One outcome per row in row order; a max_steps cap ends episodes as capped timeouts."""
    cfg = ev.EvalConfig(**TINY)
    run = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    tiles = ev.load_heldout_tiles(cfg.families, cfg.layouts, resolution=0.1)
    pool = TilePool.from_tiles(tiles, backend="numpy")
    rows = _rows(cfg.families, 2, 1, 2)
    out, _ = ev.run_episodes(
        run, pool, rows, difficulty=0.5, eval_seed=0, batch_size=3, device="cpu", max_steps=3
    )
    assert [(o["family"], o["layout"]) for o in out] == [(r[0], r[1]) for r in rows]
    assert all(o["timeout"] and o["capped"] and o["steps"] == 3 and o["time_to_goal"] is None for o in out)


def test_run_batch_calls_on_step_before_every_step_with_the_running_rows():
    """``on_step(env, running)`` sees the reset's state first and then each step's, with a mask of the
    rows still running (all of them until an episode ends)."""
    from leap.learn.evaluate.episodes import PinnedNavEnv, run_batch

    cfg = ev.EvalConfig(**TINY)
    run = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    tiles = ev.load_heldout_tiles(cfg.families, 1, resolution=0.1)
    pool = TilePool.from_tiles(tiles, backend="numpy")
    env = PinnedNavEnv(
        replace(run.env, num_envs=2, initial_difficulty=0.5), pool, pinned=torch.zeros(2, dtype=torch.int64)
    )
    seen = []
    out = run_batch(
        run,
        env,
        run.make_controller(),
        [(cfg.families[0], tiles[0].tile.seed, e) for e in range(2)],
        difficulty=[0.5, 0.5],
        max_steps=3,
        on_step=lambda e, running: seen.append((e.t.clone(), running.clone())),
    )
    assert len(out) == 2 and len(seen) == 3
    assert all(bool(m.all()) for _, m in seen)  # no episode ends within 3 steps at d = 0.5
    assert [t.tolist() for t, _ in seen] == [[0, 0], [1, 1], [2, 2]]  # the reset's state, then each step's


def test_two_runs_give_identical_tables_and_json(tmp_path):
    """Same seeds ⇒ identical table, JSON and outcomes; a different eval seed changes the episodes."""
    cfg = ev.EvalConfig(**{**TINY, "families": ("decoys",), "layouts": 1, "robustness": (0.2,)})
    runs = ev.planner_runs(["passive", "active"], [0], camera=(8, 6))
    a = ev.evaluate(runs, cfg)
    b = ev.evaluate(runs, cfg)
    assert a.episodes == b.episodes and a.robustness == b.robustness
    ta = ev.markdown_table(ev.summarize(a.episodes, cfg.families), cfg.families, config=cfg)
    assert ta == ev.markdown_table(ev.summarize(b.episodes, cfg.families), cfg.families, config=cfg)
    assert ev.results_json(a, runs) == ev.results_json(b, runs)
    assert all(np.array_equal(a.gaze[k].counts, b.gaze[k].counts) for k in a.gaze)
    c = ev.evaluate(runs, replace(cfg, eval_seed=1, robustness=()))
    assert [e["spawn_xy"] for e in c.episodes] != [e["spawn_xy"] for e in a.episodes] or [
        e["steps"] for e in c.episodes
    ] != [e["steps"] for e in a.episodes]
    # the planner's body does not read the camera: passive and active rows share outcomes
    strip = lambda rows, m: [{k: v for k, v in e.items() if k != "method"} for e in rows if e["method"] == m]  # noqa: E731
    assert strip(a.episodes, "planner-passive") == strip(a.episodes, "planner-active")
    assert a.gaze["planner-passive"].density()[12, 17] == pytest.approx(1.0)  # locked level gaze


def test_cli_planner_writes_table_json_and_figures(tmp_path, capsys, monkeypatch):
    """`leap-eval --planner` writes table.md, results.json (every episode) and four PNGs; the
    episode strip has a colourbar per colour-mapped row; --quiet prints no progress."""
    from matplotlib.image import imread

    from leap.learn import figures

    drawn = {}
    save = figures.save_png
    monkeypatch.setattr(
        figures,
        "save_png",
        lambda fig, path, **kw: drawn.setdefault(Path(path).stem, fig) and save(fig, path, **kw),
    )
    out = tmp_path / "eval"
    rc = ev.main(
        [
            "--planner",
            "--planner-gaze",
            "passive",
            "active",
            "--families",
            "decoys",
            "--layouts",
            "2",
            "--episodes",
            "1",
            "--difficulty",
            "0.1",
            "--robustness",
            "0.1",
            "0.2",
            "--robustness-layouts",
            "1",
            "--robustness-episodes",
            "1",
            "--camera",
            "8",
            "6",
            "--backend",
            "numpy",
            "--batch-size",
            "4",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    table = (out / "table.md").read_text()
    assert "`planner-passive` (scripted baseline)" in table and "`decoys`" in table
    doc = json.loads((out / "results.json").read_text())
    assert len(doc["episodes"]) == 2 * 2 * 1  # 2 gaze rows × 2 layouts × 1 episode
    assert len(doc["robustness_episodes"]) == 2 * 2 * 1  # 2 rows × 2 distances × 1 layout × 1 episode
    assert set(doc["episodes"][0]) >= {
        "method",
        "seed",
        "family",
        "layout",
        "episode",
        "success",
        "fall",
        "timeout",
        "out_of_tile",
        "steps",
        "time_to_goal",
    }
    assert all(e["layout"] >= C.HELDOUT_SEED_OFFSET for e in doc["episodes"])
    for name in ("robustness", "gaze", "rollouts", "episode"):
        img = imread(out / f"{name}.png")
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    captured = capsys.readouterr()
    assert "planner-passive" in captured.out
    assert "leap-eval:" not in captured.err  # --quiet
    labels = [ax.get_ylabel() for ax in drawn["episode"].axes if not ax.get_images() and not ax.lines]
    assert labels == ["z-depth [m]", "μ̂ [m] (fine)", "μ̂ [m] (coarse)", "terrain height [m]"]
    assert "1 s.e. over n = 1 episodes per point" in drawn["robustness"]._suptitle.get_text()


def test_cli_requires_an_agent(capsys):
    """Neither --checkpoint nor --planner is a usage error."""
    with pytest.raises(SystemExit):
        ev.main(["--families", "decoys"])


def _fake_checkpoint(path, *, variant, seed):
    from leap.learn.checkpoint import save_checkpoint
    from leap.learn.config import cpu
    from leap.learn.policy import ActorCritic

    cfg = cpu(variant, seed=seed, num_envs=4, env=cpu_test_config(camera=Intrinsics(width=8, height=6)))
    torch.manual_seed(seed)
    policy = ActorCritic(variant=variant, config=cfg.policy)
    save_checkpoint(path, {"config": repr(cfg), "variant": variant, "policy": policy.state_dict()})
    return policy


def test_checkpoint_runs_rebuild_policy_and_config(tmp_path):
    """load_policy_run restores the weights, the variant, the image size and the training seed."""
    policy = _fake_checkpoint(tmp_path / "a.pt", variant="sweep", seed=7)
    run = ev.load_policy_run(tmp_path / "a.pt")
    assert (run.name, run.seed, run.variant.value, run.resolution) == ("sweep", 7, "sweep", 0.1)
    assert (run.env.camera.width, run.env.camera.height) == (8, 6)
    assert run.training_seeds == (0, 1, 2, 3)
    ctrl = run.make_controller()
    obs = {
        k: torch.randn(2, *s)
        for k, s in __import__("leap.learn.policy", fromlist=["OBS_SHAPES"]).OBS_SHAPES.items()
    }
    assert torch.equal(ctrl.act(None, obs), policy.eval().act_deterministic(obs))
    with pytest.raises(FileNotFoundError):
        ev.load_policy_run(tmp_path / "missing.pt")


def test_exported_policy_file_loads_like_its_checkpoint(tmp_path):
    """export_policy keeps what leap-eval needs (same actions), drops the rest, and is refused by --resume."""
    from leap.learn.checkpoint import POLICY_KIND, export_policy, load_checkpoint, save_checkpoint

    policy = _fake_checkpoint(tmp_path / "a.pt", variant="gt", seed=2)
    state = load_checkpoint(tmp_path / "a.pt")
    save_checkpoint(tmp_path / "a.pt", {**state, "ppo": {"big": torch.zeros(1000)}, "ranks": [{"env": 1}]})
    export_policy(tmp_path / "a.pt", tmp_path / "gt.pt")
    small = load_checkpoint(tmp_path / "gt.pt")
    assert small["kind"] == POLICY_KIND and "ppo" not in small and "ranks" not in small
    run = ev.load_policy_run(tmp_path / "gt.pt")
    assert (run.name, run.seed) == ("gt", 2)
    from leap.learn.policy import OBS_SHAPES

    obs = {k: torch.randn(3, *s) for k, s in OBS_SHAPES.items()}
    assert torch.equal(run.make_controller().act(None, obs), policy.eval().act_deterministic(obs))

    from leap.learn import train as T

    cfg = __import__("leap.learn.config", fromlist=["cpu"]).cpu("gt", resume=str(tmp_path / "gt.pt"))
    with pytest.raises(ValueError, match="policy file"):
        T._check_compatible(small, cfg, None)


def test_export_refuses_a_file_without_a_policy(tmp_path):
    """A checkpoint without policy weights is refused, naming what is missing."""
    from leap.learn.checkpoint import export_policy, save_checkpoint

    save_checkpoint(tmp_path / "x.pt", {"iteration": 3})
    with pytest.raises(ValueError, match="policy"):
        export_policy(tmp_path / "x.pt", tmp_path / "y.pt")
    assert not (tmp_path / "y.pt").exists()


def test_export_cli_reports_a_bad_file_in_one_line(tmp_path, capsys):
    """`python -m leap.learn.checkpoint` on a missing or policy-less file: status 2, one line."""
    from leap.learn.checkpoint import _main, save_checkpoint

    save_checkpoint(tmp_path / "x.pt", {"iteration": 3})
    for src, want in ((tmp_path / "x.pt", "lacks"), (tmp_path / "nope.pt", "does not exist")):
        assert _main([str(src), str(tmp_path / "y.pt")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and want in err[0], err
    assert not (tmp_path / "y.pt").exists()


def test_shipped_prefix_resolves_or_names_what_is_shipped():
    """shipped:<name> of an unknown variant lists the shipped ones; plain paths pass through."""
    assert ev.resolve_checkpoint("runs/a.pt") == Path("runs/a.pt")
    with pytest.raises(ValueError, match="no shipped policy 'nope'"):
        ev.resolve_checkpoint("shipped:nope")
    for name, path in ev.shipped_policies().items():
        assert ev.resolve_checkpoint(f"shipped:{name}") == path and path.is_file()


def test_shipped_sets_resolve_and_reject_unknown_names():
    """shipped:paper/<variant> picks the paper set; an unknown set or variant is a ValueError naming it."""
    for name, path in ev.shipped_policies("paper").items():
        assert ev.resolve_checkpoint(f"shipped:paper/{name}") == path and path.parent.name == "paper"
        assert ev.shipped_name(name, "paper") == f"shipped:paper/{name}"
    assert ev.shipped_name("active") == "shipped:active"
    with pytest.raises(ValueError, match="no shipped policy set 'gpu'"):
        ev.resolve_checkpoint("shipped:gpu/active")
    with pytest.raises(ValueError, match=r"no shipped policy 'paper/nope'.*paper set"):
        ev.resolve_checkpoint("shipped:paper/nope")
    with pytest.raises(ValueError, match="shipped policy set must be one of cpu, paper"):
        ev.shipped_policies("gpu")
    from leap.learn.evaluate.cli import parse_args

    assert parse_args(["--shipped"]).shipped == "cpu"
    assert parse_args(["--shipped", "paper"]).shipped == "paper"
    assert parse_args([]).shipped is None


def test_shipped_paper_policies_are_the_paper_preset():
    """The paper set holds the four variants at the paper's sensor and tile resolution, trained on
    seeds disjoint from the held-out layouts; --shipped paper names them all."""
    shipped = ev.shipped_policies("paper")
    assert sorted(shipped) == sorted(v.value for v in Variant)
    for name in shipped:
        run = ev.load_policy_run(f"shipped:paper/{name}")
        assert run.name == name and run.resolution == 0.025
        assert (run.env.camera.width, run.env.camera.height) == (200, 116)
        ev.check_heldout(ev.heldout_seeds(100), run.training_seeds)


def test_shipped_recipe_policy_is_the_recipe_at_the_papers_size():
    """The recipe set holds the ablation's winning Active policy: the paper's sensor and tile
    resolution, the recipe's bounded σ, input normalisation, executed-command history and per-family
    tile sampling, trained on seeds disjoint from the held-out and validation layouts."""
    from leap.learn.validation import validation_seeds

    shipped = ev.shipped_policies("recipe")
    assert "active" in shipped
    run = ev.load_policy_run("shipped:recipe/active")
    assert run.name == "active" and run.resolution == 0.025
    assert (run.env.camera.width, run.env.camera.height) == (200, 116)
    assert run.env.tile_sampling == "family" and run.env.history_action == "command"
    assert run.policy.config.log_std_bounds is not None and run.policy.config.normalize_obs
    ev.check_heldout(ev.heldout_seeds(100), run.training_seeds)
    assert not set(run.training_seeds) & set(validation_seeds(100))
    from leap.learn.evaluate.cli import parse_args

    assert parse_args(["--shipped", "recipe"]).shipped == "recipe"


def test_shipped_policies_are_the_four_variants_and_load():
    """The package ships one policy file per variant; each loads as a run of that variant whose
    training tiles do not overlap the held-out seeds."""
    shipped = ev.shipped_policies()
    assert sorted(shipped) == sorted(v.value for v in Variant)
    for name in shipped:
        run = ev.load_policy_run(f"shipped:{name}")
        assert run.name == name
        ev.check_heldout(ev.heldout_seeds(2), run.training_seeds)


def test_cli_two_checkpoints_make_one_row_with_two_seeds(tmp_path):
    """Two checkpoints of one variant (seeds 3 and 4) give one 'Passive' row over 2 seeds."""
    for s in (3, 4):
        _fake_checkpoint(tmp_path / f"p{s}.pt", variant="passive", seed=s)
    out = tmp_path / "eval"
    rc = ev.main(
        [
            "--checkpoint",
            str(tmp_path / "p3.pt"),
            "--checkpoint",
            str(tmp_path / "p4.pt"),
            "--families",
            "decoys",
            "--layouts",
            "1",
            "--episodes",
            "2",
            "--difficulty",
            "0.1",
            "--robustness",
            "--max-steps",
            "4",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["summary"]["passive"]["seeds"] == [3, 4]
    assert len(doc["episodes"]) == 2 * 2
    assert all(e["timeout"] and e["capped"] for e in doc["episodes"])
    assert "| Passive | 0.0 ± 0.0 |" in (out / "table.md").read_text()
    assert not (out / "robustness.png").exists()
    assert (out / "gaze.png").exists() and (out / "episode.png").exists()
    assert math.isfinite(doc["summary"]["passive"]["timeout"][0])


def test_cli_checkpoint_takes_several_paths_after_one_flag():
    """``--checkpoint a b`` and ``--checkpoint a --checkpoint b`` name the same two runs."""
    from leap.learn.evaluate.cli import parse_args

    one = parse_args(["--checkpoint", "a.pt", "b.pt", "--layouts", "1"])
    two = parse_args(["--checkpoint", "a.pt", "--checkpoint", "b.pt"])
    assert one.checkpoint == two.checkpoint == ("a.pt", "b.pt") and one.layouts == 1


def test_cli_reads_the_flags_as_argparse_did():
    """``--shipped`` alone before another flag is the cpu set; ``--checkpoint=PATH`` joins the others;
    ``--robustness`` alone skips the sweep; unset robustness layouts and rollout episodes follow
    --layouts and --episodes; a bad value is tyro's usage error (exit 2)."""
    from leap.learn.evaluate.cli import parse_args

    a = parse_args(
        ["--shipped", "--checkpoint=a.pt", "--layouts", "2", "--checkpoint", "b.pt", "--robustness"]
    )
    assert a.shipped == "cpu" and a.checkpoint == ("a.pt", "b.pt") and a.robustness == ()
    cfg = parse_args(["--planner", "--layouts", "2", "--episodes", "3", "--camera", "8", "6"]).protocol()
    assert (cfg.robustness_layouts, cfg.rollout_episodes) == (2, 3)
    with pytest.raises(SystemExit) as e:
        parse_args(["--families", "mesas"])
    assert e.value.code == 2


def test_cli_evaluates_the_shipped_policies_out_of_the_box(tmp_path):
    """leap-eval --shipped runs all four packaged policies (one near-goal episode each) into one table."""
    out = tmp_path / "eval"
    args = ["--shipped", "--families", "decoys", "--layouts", "1", "--episodes", "1", "--difficulty", "0.05"]
    rc = ev.main([*args, "--robustness", "--out", str(out)])
    assert rc == 0
    table = (out / "table.md").read_text()
    for row in ("Passive", "Sweep", "Active", "GT"):
        assert row in table
