"""Bad invocations of every command line: one line on stderr, exit status 2, no
traceback, and nothing built, trained or solved.

Each case runs a command's ``main(argv)`` in-process. Missing optional packages (warp, taichi,
mujoco, mujoco_warp, onnx) are simulated by putting ``None`` into ``sys.modules`` (so importing them
fails and ``importlib.util.find_spec`` finds nothing) and dropping leap's cached backend instance;
a machine without CUDA by patching ``torch.cuda.is_available``. The checks these commands add
(``leap.cli_checks``) print exactly one line ``<prog>: error: …``; argparse's own usage errors
print the usage first and end with that line; tyro's are one boxed message. The
:func:`test_*_falls_back` / ``skips`` tests check the defaults that need an optional backend.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

import leap.api as api
from leap.bench import cli as bench_cli
from leap.go2 import cli as go2_cli
from leap.learn import train as train_cli
from leap.learn.evaluate import cli as eval_cli
from leap.terrain import cli as terrain_cli

REPO = Path(__file__).resolve().parents[1]
PI_LOCO = str(REPO / "leap" / "go2" / "data" / "pi_loco.pt")


def _export_main(argv):
    from leap import export

    return export.main(argv)


MAINS = {
    "leap-train": train_cli.main,
    "leap-eval": eval_cli.main,
    "leap-terrains": terrain_cli.main,
    "leap-bench": bench_cli.main,
    "leap-go2": go2_cli.main,
    "leap-export": _export_main,
}


# -- simulated machines ---------------------------------------------------------------------------
def _without_backend(monkeypatch, name: str) -> None:
    """Make the ``name`` backend's library unimportable and leap's backend of that name unloaded."""
    api.registered_backends()  # load the entry points first, so the registry is complete
    monkeypatch.setitem(sys.modules, name, None)
    for mod in [
        m for m in sys.modules if m == f"leap.backends.{name}" or m.startswith(f"leap.backends.{name}.")
    ]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.delitem(api._INSTANCES, name, raising=False)


@pytest.fixture
def no_warp(monkeypatch):
    _without_backend(monkeypatch, "warp")


@pytest.fixture
def no_taichi(monkeypatch):
    _without_backend(monkeypatch, "taichi")


@pytest.fixture
def no_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)


@pytest.fixture
def one_gpu(monkeypatch):
    """A machine that reports one CUDA device (only ever asked for a missing second one)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)


@pytest.fixture
def no_modules(monkeypatch):
    def hide(*names):
        for n in names:
            monkeypatch.setitem(sys.modules, n, None)

    return hide


@pytest.fixture
def blocker(tmp_path) -> Path:
    """A regular file where an output directory would go."""
    f = tmp_path / "a-file"
    f.write_text("not a directory\n")
    return f


# -- the cases ------------------------------------------------------------------------------------
# (id, prog, argv, fixtures, kind, expected words); in argv "{file}" is a regular file, "{tmp}" a fresh
# directory. kind: "own" (one line from leap.cli_checks or the command's own checks), "argparse"
# (usage, then one error line) or "tyro" (tyro's usage message).
# fmt: off
CASES = [
    # leap-train ---------------------------------------------------------------------------------
    ("train-backend-foo", "leap-train", ["--backend", "foo"], [], "own", ["--backend foo", "numpy"]),
    ("train-cpu-backend-foo", "leap-train", ["--preset", "cpu", "--backend", "foo"], [], "own", ["--backend foo"]),
    ("train-no-args", "leap-train", [], ["no_cuda"], "own", ["CUDA", "--preset cpu", "--device cpu"]),
    ("train-paper", "leap-train", ["--preset", "paper"], ["no_cuda"], "own", ["paper preset", "--preset cpu"]),
    ("train-fast", "leap-train", ["--preset", "fast"], ["no_cuda"], "own", ["fast preset", "--device cpu"]),
    ("train-gt-no-args", "leap-train", ["--variant", "gt"], ["no_cuda"], "own", ["CUDA"]),
    ("train-device-cuda", "leap-train", ["--device", "cuda"], ["no_cuda"], "own", ["--device cuda", "--device cpu"]),
    ("train-cpu-device-cuda", "leap-train", ["--preset", "cpu", "--device", "cuda"], ["no_cuda"], "own", ["--device cuda"]),
    ("train-device-cuda1", "leap-train", ["--preset", "cpu", "--device", "cuda:1"], ["no_cuda"], "own", ["cuda:1"]),
    ("train-device-cuda3-of-1", "leap-train", ["--preset", "cpu", "--device", "cuda:3"], ["one_gpu"], "own", ["cuda:3", "1 CUDA device"]),
    ("train-device-bogus", "leap-train", ["--preset", "cpu", "--device", "bogus"], [], "own", ["--device bogus"]),
    ("train-log-dir-under-file", "leap-train", ["--preset", "cpu", "--log-dir", "{file}/run"], [], "own", ["--log-dir", "is a file"]),
    ("train-log-dir-is-file", "leap-train", ["--preset", "cpu", "--log-dir", "{file}"], [], "own", ["--log-dir", "not a directory"]),
    ("train-log-dir-deep-under-file", "leap-train", ["--preset", "cpu", "--log-dir", "{file}/a/b/c"], [], "own", ["--log-dir"]),
    ("train-resume-under-file", "leap-train", ["--preset", "cpu", "--resume", "{file}/checkpoint.pt"], [], "own", ["checkpoint.pt"]),
    ("train-resume-missing", "leap-train", ["--preset", "cpu", "--resume", "{tmp}/nope/checkpoint.pt"], [], "own", ["checkpoint.pt"]),
    ("train-resume-log-dir-under-file", "leap-train", ["--preset", "cpu", "--resume", "{tmp}/c.pt", "--log-dir", "{file}/x"], [], "own", ["--log-dir"]),
    ("train-backend-warp-missing", "leap-train", ["--preset", "cpu", "--backend", "warp"], ["no_warp"], "own", ["leap-nav[warp]", "--backend taichi"]),
    ("train-cpu-preset-taichi-missing", "leap-train", ["--preset", "cpu"], ["no_taichi"], "own", ["leap-nav[taichi]", "--backend numpy"]),
    ("train-env-backend-foo", "leap-train", ["--device", "cpu"], ["env_backend_foo"], "own", ["$LEAP_BACKEND=foo"]),
    ("train-variant-foo", "leap-train", ["--preset", "cpu", "--variant", "foo"], [], "own", ["--variant"]),
    ("train-num-envs-0", "leap-train", ["--preset", "cpu", "--num-envs", "0"], [], "tyro", ["num_envs must be ≥ 1"]),
    ("train-num-envs-families", "leap-train", ["--preset", "cpu", "--num-envs", "1"], [], "tyro", ["must be ≥ the 2 families"]),
    ("train-time-budget-negative", "leap-train", ["--preset", "cpu", "--time-budget-s", "-5"], [], "tyro", ["time_budget_s"]),
    ("train-preset-foo", "leap-train", ["--preset", "foo"], [], "own", ["--preset", "paper, fast, cpu"]),
    ("train-preset-no-value", "leap-train", ["--preset"], [], "own", ["--preset needs a value"]),
    ("train-unknown-flag", "leap-train", ["--preset", "cpu", "--no-such-flag"], [], "tyro", []),
    ("train-num-envs-abc", "leap-train", ["--preset", "cpu", "--num-envs", "abc"], [], "tyro", []),
    # leap-eval ----------------------------------------------------------------------------------
    ("eval-backend-foo", "leap-eval", ["--planner", "--backend", "foo", "--out", "{tmp}/o"], [], "own", ["--backend foo"]),
    ("eval-shipped-backend-foo", "leap-eval", ["--shipped", "--backend", "foo", "--out", "{tmp}/o"], [], "own", ["--backend foo"]),
    ("eval-backend-warp-missing", "leap-eval", ["--planner", "--backend", "warp", "--out", "{tmp}/o"], ["no_warp"], "own", ["leap-nav[warp]", "--backend taichi"]),
    ("eval-paper-backend-warp-missing", "leap-eval", ["--shipped", "paper", "--backend", "warp", "--out", "{tmp}/o"], ["no_warp"], "own", ["leap-nav[warp]"]),
    ("eval-device-cuda", "leap-eval", ["--planner", "--device", "cuda", "--out", "{tmp}/o"], ["no_cuda"], "own", ["--device cuda", "--device cpu"]),
    ("eval-device-cuda0", "leap-eval", ["--shipped", "--device", "cuda:0", "--out", "{tmp}/o"], ["no_cuda"], "own", ["cuda:0"]),
    ("eval-device-bogus", "leap-eval", ["--planner", "--device", "bogus", "--out", "{tmp}/o"], [], "own", ["--device bogus"]),
    ("eval-out-under-file", "leap-eval", ["--planner", "--out", "{file}/o"], [], "own", ["--out", "is a file"]),
    ("eval-out-is-file", "leap-eval", ["--shipped", "--out", "{file}"], [], "own", ["--out"]),
    ("eval-merge-out-under-file", "leap-eval", ["--merge", "{tmp}", "--out", "{file}/o"], [], "own", ["--out"]),
    ("eval-layouts-0", "leap-eval", ["--planner", "--layouts", "0", "--out", "{tmp}/o"], [], "own", ["--layouts"]),
    ("eval-episodes-0", "leap-eval", ["--planner", "--episodes", "0", "--out", "{tmp}/o"], [], "own", ["--episodes"]),
    ("eval-batch-size-0", "leap-eval", ["--planner", "--batch-size", "0", "--out", "{tmp}/o"], [], "own", ["--batch-size"]),
    ("eval-threads-negative", "leap-eval", ["--planner", "--threads", "-1", "--out", "{tmp}/o"], [], "own", ["--threads"]),
    ("eval-missing-checkpoint", "leap-eval", ["--checkpoint", "{tmp}/nope.pt", "--out", "{tmp}/o"], [], "own", ["nope.pt"]),
    ("eval-shipped-nope", "leap-eval", ["--shipped", "nope"], [], "tyro", ["--shipped"]),
    ("eval-nothing", "leap-eval", [], [], "own", ["--checkpoint"]),
    # leap-terrains ------------------------------------------------------------------------------
    ("terrains-backend-foo", "leap-terrains", ["--backend", "foo", "--out", "{tmp}/o"], [], "own", ["--backend foo"]),
    ("terrains-backend-warp-missing", "leap-terrains", ["--backend", "warp", "--out", "{tmp}/o"], ["no_warp"], "own", ["leap-nav[warp]", "--backend taichi"]),
    ("terrains-backend-taichi-missing", "leap-terrains", ["--backend", "taichi", "--out", "{tmp}/o"], ["no_taichi"], "own", ["leap-nav[taichi]"]),
    ("terrains-env-backend-foo", "leap-terrains", ["--out", "{tmp}/o"], ["env_backend_foo"], "own", ["$LEAP_BACKEND=foo"]),
    ("terrains-out-under-file", "leap-terrains", ["--out", "{file}/o"], [], "own", ["--out", "is a file"]),
    ("terrains-out-is-file", "leap-terrains", ["--out", "{file}"], [], "own", ["--out"]),
    ("terrains-cache-dir-under-file", "leap-terrains", ["--cache-dir", "{file}/c", "--out", "{tmp}/o"], [], "own", ["--cache-dir"]),
    ("terrains-family-mesas", "leap-terrains", ["--families", "mesas", "--out", "{tmp}/o"], [], "tyro", ["--families"]),
    ("terrains-dpi-1", "leap-terrains", ["--dpi", "1", "--out", "{tmp}/o"], [], "own", ["--dpi"]),
    # leap-bench ---------------------------------------------------------------------------------
    ("bench-raycast-backends-foo", "leap-bench", ["raycast", "--device", "cpu", "--backends", "foo"], [], "own", ["--backends foo"]),
    ("bench-eikonal-backends-foo", "leap-bench", ["eikonal", "--device", "cpu", "--backends", "numpy", "foo"], [], "own", ["--backends foo"]),
    ("bench-raycast-default-none-installed", "leap-bench", ["raycast", "--device", "cpu"], ["no_warp", "no_taichi"], "own", ["--backends", "numpy"]),
    ("bench-raycast-backends-warp-missing", "leap-bench", ["raycast", "--device", "cpu", "--backends", "warp"], ["no_warp"], "own", ["leap-nav[warp]", "--backends taichi"]),
    ("bench-raycast-baseline-column-no-warp", "leap-bench", ["raycast", "--device", "cpu", "--backends", "taichi", "--baselines", "column"], ["no_warp"], "own", ["--baselines column", "leap-nav[warp]"]),
    ("bench-belief-device-cuda", "leap-bench", ["belief", "--device", "cuda"], ["no_cuda"], "own", ["--device cuda"]),
    ("bench-train-device-cuda0", "leap-bench", ["train", "--device", "cuda:0", "--backends", "numpy"], ["no_cuda"], "own", ["--device cuda:0"]),
    ("bench-env-device-bogus", "leap-bench", ["env", "--device", "bogus"], [], "own", ["--device bogus"]),
    ("bench-tiles-json-under-file", "leap-bench", ["tiles", "--device", "cpu", "--backends", "numpy", "--json", "{file}/r.json"], [], "own", ["--json", "is a file"]),
    ("bench-belief-markdown-is-dir", "leap-bench", ["belief", "--device", "cpu", "--backends", "numpy", "--markdown", "{tmp}"], [], "own", ["--markdown", "directory"]),
    ("bench-nope", "leap-bench", ["nope"], [], "tyro", []),
    ("bench-raycast-envs-abc", "leap-bench", ["raycast", "--envs", "abc"], [], "tyro", []),
    # leap-go2 -----------------------------------------------------------------------------------
    ("go2-train-device-cuda", "leap-go2", ["train-loco", "--device", "cuda", "--out", "{tmp}/r"], ["no_cuda"], "own", ["CUDA"]),
    ("go2-train-sim-warp-cuda", "leap-go2", ["train-loco", "--sim", "warp:cuda:0", "--out", "{tmp}/r"], ["no_cuda"], "own", ["--sim"]),
    ("go2-train-sim-warp-cpu-no-mjwarp", "leap-go2", ["train-loco", "--sim", "warp:cpu", "--out", "{tmp}/r"], ["no_mujoco_warp"], "own", ["mujoco_warp", "leap-nav[mujoco-warp]", "--sim cpu"]),
    ("go2-train-out-under-file", "leap-go2", ["train-loco", "--preset", "smoke", "--out", "{file}/r"], [], "own", ["--out", "is a file"]),
    ("go2-train-no-mujoco", "leap-go2", ["train-loco", "--preset", "smoke", "--out", "{tmp}/r"], ["no_mujoco"], "own", ["mujoco", "leap-nav[mujoco]"]),
    ("go2-eval-loco-out-under-file", "leap-go2", ["eval-loco", "--out", "{file}/e"], [], "own", ["--out"]),
    ("go2-eval-loco-no-mujoco", "leap-go2", ["eval-loco", "--out", "{tmp}/e"], ["no_mujoco"], "own", ["leap-nav[mujoco]"]),
    ("go2-compare-out-under-file", "leap-go2", ["compare-loco", PI_LOCO, "--out", "{file}/c"], [], "own", ["--out"]),
    ("go2-eval-nav-backend-foo", "leap-go2", ["eval-nav", "--backend", "foo", "--out", "{tmp}/n"], [], "own", ["--backend foo"]),
    ("go2-eval-nav-backend-warp-missing", "leap-go2", ["eval-nav", "--backend", "warp", "--out", "{tmp}/n"], ["no_warp"], "own", ["leap-nav[warp]"]),
    ("go2-eval-nav-out-under-file", "leap-go2", ["eval-nav", "--out", "{file}/n"], [], "own", ["--out"]),
    ("go2-eval-nav-threads-negative", "leap-go2", ["eval-nav", "--threads", "-1", "--out", "{tmp}/n"], [], "own", ["--threads"]),
    ("go2-train-preset-nope", "leap-go2", ["train-loco", "--preset", "nope"], [], "tyro", []),
    # leap-export --------------------------------------------------------------------------------
    ("export-dst-under-file", "leap-export", ["shipped:active", "{file}/x.onnx"], [], "own", ["is a file"]),
    ("export-dst-is-dir", "leap-export", ["shipped:active", "{tmp}"], [], "own", ["directory"]),
    ("export-no-onnx", "leap-export", ["shipped:active", "{tmp}/x.onnx"], ["no_onnx"], "own", ["leap-nav[export]"]),
    ("export-exporter-foo", "leap-export", ["--exporter", "foo", "shipped:active", "{tmp}/x.onnx"], [], "tyro", ["--exporter"]),
]
# fmt: on


def _run(prog: str, argv: list[str], capsys) -> tuple[int, str]:
    """``main(argv)``'s exit status (a returned int or a SystemExit's code) and its stderr."""
    capsys.readouterr()
    try:
        rc = MAINS[prog](argv)
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    _, err = capsys.readouterr()
    return (0 if rc is None else rc), err


@pytest.mark.parametrize(
    ("prog", "argv", "fixtures", "kind", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_invocation_is_one_line_and_exit_2(
    prog, argv, fixtures, kind, words, request, tmp_path, blocker, capsys, monkeypatch
):
    """Exit status 2, no traceback; the commands' own checks print exactly one line ``<prog>: error: …``
    that names the flag and the fix; argparse's end with that line; tyro's are its usage message."""
    hide = request.getfixturevalue("no_modules")
    for name in fixtures:
        if name == "env_backend_foo":
            monkeypatch.setenv("LEAP_BACKEND", "foo")
        elif name == "no_mujoco":
            hide("mujoco")
        elif name == "no_mujoco_warp":
            hide("mujoco_warp")
        elif name == "no_onnx":
            hide("onnx", "onnxruntime")
        else:
            request.getfixturevalue(name)
    # Nothing may be built: any tile solve or training step fails the test loudly.
    monkeypatch.setattr(train_cli, "train", _forbidden_train)
    monkeypatch.setattr(eval_cli, "evaluate", _forbidden("evaluate"))
    monkeypatch.setattr(terrain_cli.cache, "load_or_solve_many", _forbidden("solve"))
    monkeypatch.setattr(terrain_cli, "solve_tiles", _forbidden("solve"))
    monkeypatch.setattr(bench_cli, "run", _forbidden("bench run"))
    monkeypatch.setattr("leap.go2.train.train", _forbidden("train-loco"))
    monkeypatch.setattr("leap.go2.evaluate.evaluate", _forbidden("eval-loco"))
    monkeypatch.setattr("leap.go2.fullbody.main_eval_nav", _forbidden("eval-nav"))
    workdir = tmp_path / "work"
    workdir.mkdir()
    argv = [a.replace("{file}", str(blocker)).replace("{tmp}", str(workdir)) for a in argv]
    before = sorted(p.name for p in workdir.iterdir())

    rc, err = _run(prog, argv, capsys)

    assert rc == 2, (rc, err)
    assert "Traceback" not in err and "forbidden" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    if kind == "own":
        assert len(lines) == 1, err
        assert lines[0].startswith(f"{prog}") and ": error: " in lines[0], err
    elif kind == "argparse":
        assert lines[0].startswith("usage:") and lines[-1].startswith(f"{prog}: error: "), err
    else:  # tyro: a usage message, no Python exception
        assert lines, err
    for w in words:
        assert w in err, (w, err)
    assert sorted(p.name for p in workdir.iterdir()) == before  # nothing created
    assert blocker.read_text() == "not a directory\n"


def _forbidden_train(cfg, dist_info=None):
    """leap-train's ``train``: only its checkpoint checks (which run first) may speak."""
    if cfg.resume is not None:
        from leap.learn import checkpoint as ckpt

        ckpt.load_checkpoint(cfg.resume)  # raises CheckpointError for a missing or bad file
    raise AssertionError("forbidden: train was called by a bad invocation")


def _forbidden(what: str):
    def f(*args, **kwargs):
        raise AssertionError(f"forbidden: {what} was called by a bad invocation")

    return f


def test_at_least_49_cases_over_every_cli():
    assert len(CASES) >= 49
    assert {c[1] for c in CASES} == set(MAINS)


# -- defaults that need an optional backend -------------------------------------------------------
def test_eval_shipped_paper_without_warp_falls_back(no_warp, tmp_path, capsys, monkeypatch):
    """``--shipped paper`` (trained with warp) on a machine without warp evaluates with an installed
    backend, saying so in one note line; nothing else is printed before the evaluation."""
    seen = {}

    def fake_evaluate(runs, cfg, progress=None):
        seen["backends"] = {r.backend for r in runs}
        seen["cfg_backend"] = cfg.backend
        raise SystemExit(0)

    monkeypatch.setattr(eval_cli, "evaluate", fake_evaluate)
    rc, err = _run("leap-eval", ["--shipped", "paper", "--quiet", "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err
    assert seen["backends"] == {"taichi"} and seen["cfg_backend"] is None
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("leap-eval: note: "), err
    assert "warp" in lines[0] and "taichi" in lines[0] and "leap-nav[warp]" in lines[0]


def test_eval_shipped_paper_without_warp_or_taichi_uses_numpy(
    no_warp, no_taichi, tmp_path, capsys, monkeypatch
):
    seen = {}

    def fake_evaluate(runs, cfg, progress=None):
        seen["backends"] = {r.backend for r in runs}
        raise SystemExit(0)

    monkeypatch.setattr(eval_cli, "evaluate", fake_evaluate)
    rc, err = _run("leap-eval", ["--shipped", "paper", "--quiet", "--out", str(tmp_path / "o")], capsys)
    assert rc == 0 and seen["backends"] == {"numpy"}, err
    assert "Traceback" not in err and err.count("leap-eval: note:") == 1


def test_bench_raycast_default_backends_skip_warp(no_warp, capsys, monkeypatch):
    """``leap-bench raycast`` with its default backends (taichi, warp) and baselines (Warp BVHs) on a
    machine without warp measures taichi alone, with a note per skipped backend or baseline."""
    seen = {}
    monkeypatch.setattr(bench_cli, "run", lambda kind, cfg: seen.update(kind=kind, cfg=cfg))
    rc, err = _run("leap-bench", ["raycast", "--device", "cpu"], capsys)
    assert rc == 0, err
    assert seen["kind"] == "raycast"
    assert seen["cfg"].backends == ("taichi",) and seen["cfg"].baselines == ()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 3 and all(line.startswith("leap-bench raycast: note: skipping") for line in lines), (
        err
    )
    assert "Traceback" not in err and "leap-nav[warp]" in err


def test_checks_pass_on_good_invocations(tmp_path, capsys, monkeypatch):
    """The checks let good invocations through unchanged (the commands' builders are stubbed)."""
    seen = {}

    class Reached(Exception):
        pass

    def fake_train(cfg, dist_info=None):
        seen["train"] = cfg
        raise Reached

    monkeypatch.setattr(train_cli, "train", fake_train)
    with pytest.raises(Reached):
        train_cli.main(["--preset", "cpu", "--log-dir", str(tmp_path / "run")])
    assert seen["train"].log_dir == str(tmp_path / "run")
    monkeypatch.setattr(bench_cli, "run", lambda kind, cfg: seen.update(bench=cfg))
    bench_cli.main(["eikonal", "--device", "cpu", "--backends", "numpy", "--json", str(tmp_path / "b.json")])
    assert seen["bench"].backends == ("numpy",)
    assert not (tmp_path / "run").exists()
