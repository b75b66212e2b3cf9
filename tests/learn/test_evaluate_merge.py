"""Tests of the evaluation's batching of spawn distances, its on-device gaze histogram and
``leap-eval --merge`` (one protocol run in shards)."""

from __future__ import annotations

import gzip
import json
import shutil

import numpy as np
import pytest
import torch

from leap import constants as C
from leap.learn import evaluate as ev
from leap.learn.env import TilePool
from leap.learn.evaluate.protocol import _rows

TINY = dict(
    families=("decoys", "bridges"),
    layouts=2,
    episodes=1,
    difficulty=0.1,
    robustness=(0.1, 0.3),
    robustness_layouts=1,
    robustness_episodes=1,
    rollout_episodes=1,
    batch_size=8,
    backend="numpy",
)


# one torch thread; held-out tiles solved once into a private cache for this module (conftest.py)
pytestmark = pytest.mark.usefixtures("single_thread", "heldout_tile_cache")


@pytest.fixture(scope="module")
def planner_pool(heldout_tile_cache):
    cfg = ev.EvalConfig(**TINY)
    tiles = ev.load_heldout_tiles(cfg.families, cfg.layouts, resolution=0.1)
    return cfg, TilePool.from_tiles(tiles, backend="numpy")


# -- spawn distances per row ------------------------------------------------------------------------
def test_rows_of_several_distances_share_a_batch(planner_pool):
    """Per-row d: each outcome records its row's d, the spawns lie on the chain at that d, and the
    rows of one d give what a run at that d alone gives (same batches, same seeds)."""
    cfg, pool = planner_pool
    run = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    rows = _rows(cfg.families, 2, 1, 2)  # 4 rows
    d = [0.05] * 4 + [0.9] * 4
    kw = dict(eval_seed=3, batch_size=1, device="cpu", max_steps=2)
    mixed, _ = ev.run_episodes(run, pool, rows + rows, difficulty=d, **kw)
    assert [o["difficulty"] for o in mixed] == pytest.approx(d)
    alone, _ = ev.run_episodes(run, pool, rows, difficulty=0.05, **kw)
    assert mixed[:4] == alone
    # far spawns start farther from the goal than near ones on every tile
    near = np.array([o["spawn_xy"] for o in mixed[:4]])
    far = np.array([o["spawn_xy"] for o in mixed[4:]])
    tiles = torch.tensor([r[3] for r in rows])
    chain_near = pool.chain_point(tiles, torch.full((4,), 0.05)).numpy()
    chain_far = pool.chain_point(tiles, torch.full((4,), 0.9)).numpy()
    assert np.linalg.norm(near - chain_near, axis=1).max() < np.linalg.norm(near - chain_far, axis=1).min()
    assert np.linalg.norm(far - chain_far, axis=1).max() < np.linalg.norm(far - chain_near, axis=1).min()


def test_per_row_difficulty_is_validated(planner_pool):
    cfg, pool = planner_pool
    run = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    rows = _rows(cfg.families, 1, 1, 2)
    with pytest.raises(ValueError, match="one per row"):
        ev.run_episodes(run, pool, rows, difficulty=[0.5], eval_seed=0, batch_size=2, device="cpu")
    with pytest.raises(ValueError, match=r"difficulty must be in \[0, 1\]"):
        ev.run_episodes(run, pool, rows, difficulty=[0.5, 1.5], eval_seed=0, batch_size=2, device="cpu")


def test_gaze_histogram_accumulates_on_the_angles_device():
    """Counts stay on the device between reads; reading folds them in; merge adds; a second device
    (here: float64 CPU after float32) joins the same totals."""
    h = ev.GazeHistogram()
    h.add(torch.zeros(3), torch.zeros(3))
    h.add(torch.full((2,), C.PAN_LIMIT), torch.full((2,), -C.TILT_LIMIT))
    assert h.counts.sum() == 5 and h.counts[12, 17] == 3 and h.counts[0, -1] == 2
    h.add(torch.zeros(1, dtype=torch.float64), torch.zeros(1, dtype=torch.float64))
    assert h.counts[12, 17] == 4
    g = ev.GazeHistogram()
    g.add(torch.zeros(1), torch.zeros(1))
    h.merge(g)
    assert h.counts[12, 17] == 5 and h.density().sum() == pytest.approx(1.0)
    assert np.array_equal(ev.GazeHistogram.from_counts(h.counts.tolist()).density(), h.density())
    with pytest.raises(ValueError, match="counts must have shape"):
        ev.GazeHistogram.from_counts([[1, 2]])


# -- merging shards -------------------------------------------------------------------------------
def _cli(out, *extra):
    return ev.main(
        [
            "--planner",
            "--families",
            "decoys",
            "bridges",
            "--layouts",
            "2",
            "--episodes",
            "1",
            "--difficulty",
            "0.1",
            "--robustness",
            "0.1",
            "0.3",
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
            "8",
            "--quiet",
            "--out",
            str(out),
            *extra,
        ]
    )


@pytest.fixture(scope="module")
def shards(tmp_path_factory, heldout_tile_cache):
    """One evaluation of two rows, and the same two rows run as two shards."""
    root = tmp_path_factory.mktemp("shards")
    assert _cli(root / "joint", "--planner-gaze", "passive", "active") == 0
    assert _cli(root / "a", "--planner-gaze", "passive") == 0
    assert _cli(root / "b", "--planner-gaze", "active") == 0
    return root


def test_merged_shards_equal_one_joint_evaluation(shards, tmp_path, capsys):
    """Merging the shards gives the joint run's table, summaries and episodes (the episodes of a run
    depend on its own seeds only); the merged directory holds the table, JSON and Fig. 5–6."""
    from matplotlib.image import imread

    capsys.readouterr()
    out = tmp_path / "merged"
    assert ev.main(["--merge", str(shards / "a"), str(shards / "b" / "results.json"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    joint = json.loads((shards / "joint" / "results.json").read_text())
    merged = json.loads((out / "results.json").read_text())
    assert (out / "table.md").read_text() == (shards / "joint" / "table.md").read_text()
    assert (out / "table.md").read_text() in printed
    key = lambda e: (e["method"], e["family"], e["layout"], e["episode"], e["difficulty"])  # noqa: E731
    for k in ("episodes", "robustness_episodes"):
        assert sorted(merged[k], key=key) == sorted(joint[k], key=key)
    assert merged["summary"] == joint["summary"]
    assert merged["robustness_summary"] == joint["robustness_summary"]
    assert merged["gaze_dwell"] == joint["gaze_dwell"]
    assert merged["gaze_trace"] == joint["gaze_trace"] and set(merged["gaze_trace"]) == {
        "planner-passive",
        "planner-active",
    }
    assert [m["source"] for m in merged["merged_from"]] == [
        str(shards / "a"),
        str(shards / "b" / "results.json"),
    ]
    for name in ("robustness", "gaze"):
        assert imread(out / f"{name}.png").shape[0] > 100
    assert not (out / "rollouts.png").exists()


def test_merge_reads_gzip_and_sums_gaze_of_one_row(shards, tmp_path):
    """A row split over shards by seed sums its dwell counts; .json.gz files are read; shards may
    differ in batch size."""
    a = json.loads((shards / "a" / "results.json").read_text())
    b = json.loads(json.dumps(a))
    b["config"]["batch_size"] = 3  # how a shard ran may differ; its protocol may not
    for r in b["runs"]:
        r["seed"] = 7
    for e in b["episodes"] + b["robustness_episodes"]:
        e["seed"] = 7
    gz = tmp_path / "b.json.gz"
    with gzip.open(gz, "wt", encoding="utf-8") as f:
        json.dump(b, f)
    doc = ev.merge_results([a, ev.load_results(gz)])
    counts = np.asarray(doc["gaze_dwell"]["planner-passive"]["counts_tilt_by_pan"])
    assert counts.sum() == 2 * np.asarray(a["gaze_dwell"]["planner-passive"]["counts_tilt_by_pan"]).sum()
    assert doc["summary"]["planner-passive"]["seeds"] == [0, 7]


def test_merge_refuses_other_protocols_repeated_rows_and_bad_files(shards, tmp_path, capsys):
    a = json.loads((shards / "a" / "results.json").read_text())
    other = json.loads(json.dumps(a))
    other["config"]["layouts"] = 3
    other["runs"][0]["seed"] = 9
    with pytest.raises(ValueError, match="config layouts = 3 differs"):
        ev.merge_results([a, other], ["a", "other"])
    with pytest.raises(ValueError, match="row 'planner-passive' seed 0 is also in a"):
        ev.merge_results([a, a], ["a", "again"])
    with pytest.raises(ValueError, match="at least one"):
        ev.merge_results([])
    with pytest.raises(FileNotFoundError, match="no leap-eval results"):
        ev.load_results(tmp_path / "missing")
    (tmp_path / "x.json").write_text('{"config": {}}')
    with pytest.raises(ValueError, match="missing runs"):
        ev.load_results(tmp_path / "x.json")
    # the CLI: one-line error, exit status 2, nothing written
    assert ev.main(["--merge", str(shards / "a"), str(shards / "a"), "--out", str(tmp_path / "o")]) == 2
    assert "is also in" in capsys.readouterr().err and not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        ev.main(["--merge", str(shards / "a"), "--planner"])
    shutil.rmtree(tmp_path / "o", ignore_errors=True)
