"""`leap-bench` runs end to end on CPU at tiny sizes, baselines included."""

from __future__ import annotations

import json

import pytest
import torch

from leap.bench.cli import check_invocation, main
from leap.bench.env import EnvBench
from leap.cli_checks import CLIError

pytest.importorskip("warp")

TINY = ["--device", "cpu", "--repeats", "1", "--warmup", "0"]


def test_raycast_tiny_both_baselines_agree_with_reference(tmp_path, capsys):
    """The column-mesh BVH baseline returns the reference's depths ray by ray; the table is printed."""
    out = tmp_path / "r.json"
    main(
        [
            "raycast",
            *TINY,
            "--backends",
            "numpy",
            "--envs",
            "3",
            "--width",
            "10",
            "--height",
            "6",
            "--families",
            "islands",
            "--tiles-per-family",
            "1",
            "--resolution",
            "0.1",
            "--json",
            str(out),
        ]
    )
    result = json.loads(out.read_text())
    (row,) = result["rows"]
    assert row["rays"] == 3 * 60
    assert row["bvh_column_ms"] > 0 and row["bvh_heightfield_ms"] > 0
    assert row["column_agreement"] >= 0.99
    assert "speedup_numpy_vs_column" in row
    assert result["machine"]["device"] == "cpu"
    assert "BVH column [ms]" in capsys.readouterr().out


def test_eikonal_and_belief_tiny(tmp_path):
    """The eikonal and belief sub-benchmarks produce throughput rows."""
    out = tmp_path / "e.json"
    main(
        [
            "eikonal",
            *TINY,
            "--backends",
            "numpy",
            "--tiles",
            "2",
            "--distinct",
            "1",
            "--resolution",
            "0.2",
            "--json",
            str(out),
        ]
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["tiles_per_s"] > 0 and row["residual"] < 1e-5
    out = tmp_path / "b.json"
    main(["belief", *TINY, "--backends", "numpy", "--envs", "4", "--points", "50", "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["env_updates_per_s"] > 0


def test_tiles_tiny(tmp_path):
    """The tiles sub-benchmark solves whole tiles serially and in 2 worker processes, one row each."""
    out = tmp_path / "t.json"
    args = ["--backends", "numpy", "--tiles", "2", "--resolution", "0.2", "--workers", "1", "2"]
    main(["tiles", "--device", "cpu", *args, "--json", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["workers"] for r in rows] == [1, 2]
    assert all(r["tiles"] == 2 and r["s"] > 0 and r["tiles_per_s"] > 0 for r in rows)


def test_bad_subcommand_exits():
    """An unknown sub-benchmark is rejected by the CLI."""
    with pytest.raises(SystemExit):
        main(["nope"])


def test_env_tiny(tmp_path, monkeypatch):
    """The env sub-benchmark steps real solved tiles and reports steps/s."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "env.json"
    main(
        [
            "env",
            *TINY,
            "--backends",
            "numpy",
            "--envs",
            "2",
            "--steps",
            "2",
            "--width",
            "8",
            "--height",
            "6",
            "--families",
            "decoys",
            "--resolution",
            "0.2",
            "--json",
            str(out),
        ]
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["env_steps_per_s"] > 0 and row["envs"] == 2


def test_cuda_graphs_needs_cuda_and_a_capturable_backend(tmp_path, monkeypatch, capsys):
    """``leap-bench env/train --cuda-graphs`` refuse, before anything is built, a CPU device, and on
    CUDA a backend whose kernels a CUDA graph cannot capture (NumPy), naming the flags."""
    for kind in ("env", "train"):
        with pytest.raises(SystemExit) as e:
            main([kind, "--device", "cpu", "--backends", "numpy", "--cuda-graphs"])
        assert e.value.code == 2
        assert "--cuda-graphs needs a CUDA --device, got 'cpu'" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    cfg = EnvBench(device="cuda", backends=("numpy",), cuda_graphs=True)
    with pytest.raises(CLIError, match=r"--backends has 'numpy': pass --backends warp or drop --cuda-graphs"):
        check_invocation("env", cfg, ["env", "--device", "cuda", "--backends", "numpy", "--cuda-graphs"])


def test_train_tiny(tmp_path, monkeypatch):
    """The train sub-benchmark runs leap-train's iterations (cpu preset, 4 envs) and reports steps/s."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "train.json"
    main(
        [
            *("train", "--device", "cpu", "--backends", "numpy", "--preset", "cpu", "--envs", "4"),
            *("--warmup", "1", "--repeats", "2", "--json", str(out)),
        ]
    )
    (row,) = json.loads(out.read_text())["rows"]
    assert row["backend"] == "numpy" and row["envs"] == 4 and row["rollout"] == 32
    assert row["train_steps_per_s"] == pytest.approx(4 * 32 / row["s_per_iteration"])
    assert row["rollout_s"] > 0 and row["update_s"] > 0 and not row["bf16"]
    with pytest.raises(ValueError, match="envs must be"):
        main(["train", "--device", "cpu", "--backends", "numpy", "--envs", "0"])


def test_step_tiny_times_and_counts(tmp_path, capsys):
    """The step sub-benchmark times NavEnv steps on synthetic tiles, and with --count counts one step's
    ops and host syncs (the tables follow the row table)."""
    out = tmp_path / "s.json"
    args = ["step", *TINY, "--backends", "numpy", "--envs", "2", "--steps", "1"]
    main([*args, "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["env_steps_per_s"] > 0 and row["envs"] == 2
    capsys.readouterr()
    main([*args, "--count", "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["ops"] > 0 and row["all_reset_ops"] > row["ops"] // 2
    assert "-- a step where every episode ends" in capsys.readouterr().out


def test_accel_tiny(tmp_path):
    """The accel sub-benchmark times warp's configurations; each one hits the same rays as the first."""
    out = tmp_path / "a.json"
    main(
        [
            *("accel", *TINY, "--backends", "warp", "--warp", "1x1", "4x4", "--envs", "2"),
            *("--width", "8", "--height", "6", "--families", "pillars", "--resolution", "0.1"),
            *("--json", str(out)),
        ]
    )
    rows = json.loads(out.read_text())["rows"]
    assert [r["accel"] for r in rows] == ["1x1", "4x4"]
    assert all(r["same_hits_as_first"] and r["iterations_mean"] > 0 for r in rows)


def test_every_case_has_one_interface():
    """Each subcommand is a module with a frozen options dataclass, run and markdown."""
    import dataclasses

    from leap.bench.cli import CASES
    from leap.bench.common import Common, progress_total

    for name, case in CASES.items():
        assert issubclass(case.CONFIG, Common) and case.CONFIG.__dataclass_params__.frozen, name
        assert callable(case.run) and callable(case.markdown), name
        cfg = case.CONFIG(device="cpu")
        assert progress_total(case, cfg) >= 1 and dataclasses.asdict(cfg)
        assert case.markdown([]).startswith(f"### {name}")


def test_train_presets_are_looked_up_by_name():
    """leap-bench train's presets are leap-train's, looked up in one dict; an unknown name lists them."""
    import typing

    from leap.bench.train import TrainBench
    from leap.learn.config import PRESETS, cpu, preset

    assert set(typing.get_args(typing.get_type_hints(TrainBench)["preset"])) <= set(PRESETS)
    assert preset("cpu", "passive") == cpu("passive")
    with pytest.raises(ValueError, match="unknown preset 'nope'; choose one of paper, fast, cpu"):
        preset("nope")
