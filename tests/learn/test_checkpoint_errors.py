"""Checkpoints that fail loudly: one ``CheckpointError`` — one line on stderr, exit status
2, no traceback — for every unreadable, truncated, empty, bit-flipped, text, foreign or wrong-kind
file in every command that loads one; the SHA-256 written with each file; stale temporary files
removed; a torn last log line dropped on resume; ``--resume`` continuing in the checkpoint's own
directory; a finished run saying so."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
import torch
from fake_env import fake_env_factory
from tiny_run import tiny_config

from leap._io import remove_stale_temps, truncate_jsonl
from leap.learn import checkpoint as ckpt
from leap.learn import train as T
from leap.learn.config import TrainConfig

pytestmark = pytest.mark.usefixtures("single_thread")

REPO = Path(__file__).resolve().parents[2]
PI_LOCO = REPO / "leap" / "go2" / "data" / "pi_loco.pt"
SHIPPED_ACTIVE = REPO / "leap" / "data" / "policies" / "active.pt"
MARK = 1.2345678  # the value of the tensor whose bytes the bit-flip tests find in the file


def _tiny(log_dir, **overrides) -> TrainConfig:
    """The training run of tests/learn/test_train.py's ``tiny``: 4 fake envs × rollout 4, 4 iterations."""
    return tiny_config(log_dir, **overrides)


def _cli(*extra: str) -> list[str]:
    """``leap-train`` arguments of a tiny run (cpu preset, 2 envs, rollout 4, 2 iterations)."""
    return [
        "--preset", "cpu", "--num-envs", "2", "--rollout", "4", "--minibatches", "2", "--epochs", "1",
        "--total-steps", "16", "--families", "pillars", "--tile-seeds", "0", "--no-progress",
        "--policy.width", "16", "--policy.layers", "1", "--validate-every", "0", *extra,
    ]  # fmt: skip


@pytest.fixture
def fake_navenv(monkeypatch):
    """``leap-train`` (main) builds the fake environment instead of NavEnv (no tiles are solved)."""
    monkeypatch.setattr(T, "navenv_factory", fake_env_factory)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A good training checkpoint and policy file, and every kind of bad file, by name."""
    d = tmp_path_factory.mktemp("files")
    good = d / "good.pt"
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        T.train(_tiny(d / "run", stop_after=1), env_factory=fake_env_factory)
    finally:
        torch.set_num_threads(old)
    shutil.copy(d / "run" / T.CHECKPOINT_NAME, good)
    ckpt.export_policy(good, d / "policy.pt")
    data = good.read_bytes()
    out = {"good": good, "policy": d / "policy.pt"}
    (d / "empty.pt").write_bytes(b"")
    (d / "text.pt").write_text("this is not a checkpoint\n")
    (d / "truncated.pt").write_bytes(data[: len(data) // 2])
    (d / "header-only.pt").write_bytes(data[: ckpt.HEADER_SIZE])
    (d / "short-header.pt").write_bytes(data[:20])
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x10
    (d / "flipped.pt").write_bytes(bytes(flipped))
    magic = bytearray(data)
    magic[3] ^= 0x01  # the header's magic: neither a leap file nor a bare torch archive
    (d / "bad-magic.pt").write_bytes(bytes(magic))
    torch.save([1, 2, 3], d / "list.pt")  # a bare torch file that is not a checkpoint dict
    (d / "dir.pt").mkdir()
    for name in ("empty", "text", "truncated", "header-only", "short-header", "flipped", "bad-magic", "list"):
        out[name] = d / f"{name}.pt"
    out["dir"] = d / "dir.pt"
    out["pi_loco"] = PI_LOCO
    out["missing"] = d / "missing.pt"
    return out


BAD = (
    "empty",
    "text",
    "truncated",
    "header-only",
    "short-header",
    "flipped",
    "bad-magic",
    "list",
    "dir",
    "missing",
)


def _one_error_line(err: str, prog: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{prog}: error: "), err
    assert "Traceback" not in err
    return lines[0]


# -- the file format ------------------------------------------------------------------------------
def test_checkpoint_carries_a_checksum_and_round_trips(tmp_path):
    """save_checkpoint writes the 64-byte header (magic, format, length, SHA-256) before the payload."""
    import hashlib
    import struct

    path = ckpt.save_checkpoint(tmp_path / "c.pt", {"x": torch.arange(5), "s": "text"})
    data = path.read_bytes()
    magic, fmt, length, digest = struct.unpack("<12sIQ32s8x", data[: ckpt.HEADER_SIZE])
    assert magic == ckpt.FILE_MAGIC and fmt == ckpt.FILE_FORMAT and length == len(data) - ckpt.HEADER_SIZE
    assert digest == hashlib.sha256(data[ckpt.HEADER_SIZE :]).digest()
    state = ckpt.load_checkpoint(path)
    assert torch.equal(state["x"], torch.arange(5)) and state["s"] == "text" and state["version"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]  # no temporary file left


def _flip_inside_tensor(path: Path, offset: int = 0) -> None:
    """Flip one bit in the middle of the bytes of the tensor filled with MARK."""
    data = bytearray(path.read_bytes())
    pattern = torch.full((4,), MARK, dtype=torch.float32).numpy().tobytes()
    at = data.find(pattern)
    assert at > offset, "tensor bytes not found"
    data[at + 9] ^= 0x01
    path.write_bytes(bytes(data))


def test_one_bit_flip_inside_a_tensor_is_caught(tmp_path):
    """A single flipped bit inside a tensor's bytes raises CheckpointError naming the checksum; the same
    flip in a bare torch.save file (no checksum) loads silently with a changed value — why it exists."""
    state = {"w": torch.full((256,), MARK), "n": 3}
    path = ckpt.save_checkpoint(tmp_path / "c.pt", state)
    _flip_inside_tensor(path, ckpt.HEADER_SIZE)
    with pytest.raises(ckpt.CheckpointError, match="does not match the SHA-256 checksum"):
        ckpt.load_checkpoint(path)
    legacy = tmp_path / "legacy.pt"
    torch.save({"version": ckpt.CHECKPOINT_VERSION, **state}, legacy)
    _flip_inside_tensor(legacy)
    assert not torch.equal(ckpt.load_checkpoint(legacy)["w"], state["w"])


def test_header_damage_and_size_changes_are_caught(tmp_path):
    """A flipped bit in the stored length or digest, or bytes appended, is caught too."""
    path = ckpt.save_checkpoint(tmp_path / "c.pt", {"w": torch.ones(8)})
    data = path.read_bytes()
    for where, match in ((16, "payload bytes, its header says"), (30, "checksum")):
        bad = bytearray(data)
        bad[where] ^= 0x04
        path.write_bytes(bytes(bad))
        with pytest.raises(ckpt.CheckpointError, match=match):
            ckpt.load_checkpoint(path)
    path.write_bytes(data + b"junk")
    with pytest.raises(ckpt.CheckpointError, match="longer than written"):
        ckpt.load_checkpoint(path)
    bad = bytearray(data)
    bad[12] = 7  # the header format
    path.write_bytes(bytes(bad))
    with pytest.raises(ckpt.CheckpointError, match="header format 7"):
        ckpt.load_checkpoint(path)


@pytest.mark.parametrize("name", BAD)
def test_every_bad_file_is_one_checkpoint_error(files, name):
    """Each kind of bad file raises CheckpointError (a ValueError) with a one-line message naming it."""
    with pytest.raises(ckpt.CheckpointError) as e:
        ckpt.load_checkpoint(files[name])
    assert "\n" not in str(e.value) and str(files[name]) in str(e.value)
    if name == "missing":
        assert isinstance(e.value, FileNotFoundError)


def test_files_without_a_checksum_still_load():
    """Files written before the header existed (the shipped policies) load, unverified."""
    from leap.go2.evaluate import load_policy
    from leap.learn.evaluate import load_policy_run

    for path in (SHIPPED_ACTIVE, PI_LOCO):
        assert path.read_bytes()[:4] == b"PK\x03\x04"  # bare torch.save archives
    assert ckpt.load_checkpoint(SHIPPED_ACTIVE)["kind"] == ckpt.POLICY_KIND
    assert load_policy_run("shipped:active").name == "active"
    pytest.importorskip("mujoco")
    _, meta = load_policy(None)
    assert meta["format"] == "leap-go2-policy-v1"


def test_policy_files_carry_the_checksum_too(files):
    """export_policy (leap-train's policy file) writes the checksummed format."""
    assert files["policy"].read_bytes().startswith(ckpt.FILE_MAGIC)
    assert ckpt.load_checkpoint(files["policy"])["kind"] == ckpt.POLICY_KIND


# -- leap-train ---------------------------------------------------------------------------------
@pytest.mark.parametrize("flag", ["--resume", "--init-from"])
@pytest.mark.parametrize("name", [*BAD, "pi_loco"])
def test_leap_train_bad_file_one_line_exit_2(tmp_path, capsys, monkeypatch, fake_navenv, flag, name, files):
    """leap-train --resume / --init-from of any bad or foreign file: status 2, one line, nothing written."""
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert T.main(_cli(flag, str(files[name]), "--log-dir", str(tmp_path / "run"))) == 2
    line = _one_error_line(capsys.readouterr().err, "leap-train")
    assert str(files[name]) in line
    if name == "pi_loco" and flag == "--resume":
        assert "not a leap-train training checkpoint" in line
    assert not (tmp_path / "run").exists() and not (tmp_path / "runs").exists()


def test_leap_train_resume_refuses_a_policy_file(tmp_path, capsys, fake_navenv, files):
    """A policy file (wrong kind) is refused by --resume in one line."""
    assert T.main(_cli("--resume", str(files["policy"]), "--log-dir", str(tmp_path / "run"))) == 2
    assert "it is a policy file" in _one_error_line(capsys.readouterr().err, "leap-train")


def test_resume_without_log_dir_continues_in_the_checkpoints_directory(tmp_path, monkeypatch, fake_navenv):
    """--resume X (no --log-dir) writes the continued run next to X, not to the preset's runs/leap-cpu;
    a directory names its checkpoint.pt; an explicit --log-dir still wins."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "myrun"
    assert T.main(_cli("--log-dir", str(run), "--stop-after", "1")) == 0
    assert ckpt.load_checkpoint(run / T.CHECKPOINT_NAME)["iteration"] == 1
    assert T.main(_cli("--resume", str(run / T.CHECKPOINT_NAME))) == 0
    assert ckpt.load_checkpoint(run / T.CHECKPOINT_NAME)["iteration"] == 2
    assert not (tmp_path / "runs").exists()
    cfg = T.parse_args(_cli("--resume", str(run)))
    assert cfg.resume == str(run / T.CHECKPOINT_NAME) and cfg.log_dir == str(run)
    assert T.parse_args(_cli("--resume", str(run), "--log-dir", "elsewhere")).log_dir == "elsewhere"
    assert T.parse_args(_cli("--resume", str(run), "--log_dir=other")).log_dir == "other"
    assert T.parse_args(_cli()).log_dir == "runs/leap-cpu"


def test_resuming_a_finished_run_says_so(tmp_path, capsys, monkeypatch, fake_navenv):
    """Resuming a run at its last iteration prints that it is finished and exits 0, building nothing
    and writing nothing."""
    run = tmp_path / "run"
    assert T.main(_cli("--log-dir", str(run))) == 0
    before = (run / T.CHECKPOINT_NAME).stat().st_mtime_ns

    def no_env(*a, **k):
        raise AssertionError("a finished run builds no environment")

    monkeypatch.setattr(T, "navenv_factory", no_env)
    capsys.readouterr()
    assert T.main(_cli("--resume", str(run / T.CHECKPOINT_NAME))) == 0
    out = capsys.readouterr().out.strip()
    assert out == f"leap-train: the run in {run} is finished (2 iterations, 16 steps); nothing to do"
    assert (run / T.CHECKPOINT_NAME).stat().st_mtime_ns == before


def test_stale_temporary_files_are_removed_when_a_run_resumes(tmp_path, capsys, fake_navenv):
    """Temporary files a kill left mid-write (atomic_output's .<name>.<random>.tmp) go when a run starts
    or resumes in the directory; other files stay."""
    run = tmp_path / "run"
    assert T.main(_cli("--log-dir", str(run), "--stop-after", "1")) == 0
    stale = [run / ".checkpoint.pt.k1ll3d_x.tmp", run / ".checkpoint.compact.pt.abcdefgh.tmp"]
    keep = [run / ".notes.txt.abcdefgh.tmp", run / "checkpoint.pt.bak"]
    for p in (*stale, *keep):
        p.write_bytes(b"half a checkpoint")
    capsys.readouterr()
    assert T.main(_cli("--resume", str(run / T.CHECKPOINT_NAME))) == 0
    err = capsys.readouterr().err
    assert all(not p.exists() for p in stale) and all(p.exists() for p in keep)
    assert all(str(p) in err for p in stale)
    assert remove_stale_temps(tmp_path / "nowhere", ["checkpoint.pt"]) == []


def test_torn_metrics_line_is_dropped_on_resume(tmp_path, env_factory, monkeypatch, capsys):
    """A kill mid-append leaves a torn last line in metrics.jsonl: the resume drops it with a warning
    on stderr and logs each step once."""
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # the metrics.jsonl log
    T.train(_tiny(tmp_path, stop_after=2), env_factory=env_factory)
    log = tmp_path / "metrics.jsonl"
    with open(log, "a") as f:
        f.write('{"step": 48, "success_ra')  # the torn append
    capsys.readouterr()
    T.train(_tiny(tmp_path, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory=env_factory)
    assert "dropped a torn last line" in capsys.readouterr().err
    assert [json.loads(x)["step"] for x in log.read_text().splitlines()] == [16, 32, 48, 64]


def test_truncate_jsonl_drops_only_a_torn_last_line(tmp_path, capsys):
    """Only the last line may be torn (also invalid UTF-8 cut mid-character); one in the middle raises,
    and so does a complete last line without the key."""
    log = tmp_path / "validation.jsonl"
    log.write_bytes(b'{"step": 1}\n{"step": 2}\n{"step": 3, "x": "\xc3')
    assert truncate_jsonl(log, "step", 2) == 1
    assert log.read_text() == '{"step": 1}\n{"step": 2}\n'
    assert "line 3: dropped a torn last line" in capsys.readouterr().err
    log.write_text('{"step": 1}\n{"st\n{"step": 2}\n')
    with pytest.raises(ValueError, match="line 2: expected a JSON object"):
        truncate_jsonl(log, "step", 5)
    log.write_text('{"step": 1}\n{"other": 2}\n')
    with pytest.raises(ValueError, match="line 2: expected a JSON object"):
        truncate_jsonl(log, "step", 5)


# -- leap-eval ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [*BAD, "pi_loco"])
def test_leap_eval_bad_checkpoint_one_line_exit_2(tmp_path, capsys, files, name):
    """leap-eval --checkpoint of any bad or foreign file: status 2, one line, nothing written."""
    from leap.learn.evaluate.cli import main

    argv = [
        "--checkpoint",
        str(files[name]),
        "--layouts",
        "1",
        "--episodes",
        "1",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err, "leap-eval")
    assert str(files[name]) in line
    assert not (tmp_path / "o").exists()


# -- leap-go2 -----------------------------------------------------------------------------------
def _go2(argv: list[str], capsys) -> str:
    from leap.go2.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2, argv
    return _one_error_line(capsys.readouterr().err, f"leap-go2 {argv[0]}")


@pytest.mark.parametrize("name", [*BAD, "good", "policy"])
def test_leap_go2_eval_and_compare_loco_bad_policy(tmp_path, capsys, monkeypatch, files, name):
    """eval-loco --policy / compare-loco of a bad file, or of a leap-train navigation file (foreign
    here): status 2, one line naming it."""
    pytest.importorskip("mujoco")
    monkeypatch.setenv("MUJOCO_GL", "egl")
    bad = str(files[name])
    assert bad in _go2(["eval-loco", "--policy", bad, "--out", str(tmp_path / "e")], capsys)
    assert bad in _go2(["compare-loco", str(PI_LOCO), bad, "--out", str(tmp_path / "c")], capsys)
    assert not (tmp_path / "e").exists() and not (tmp_path / "c").exists()


@pytest.mark.parametrize("name", ["empty", "text", "truncated", "flipped", "pi_loco"])
def test_leap_go2_eval_nav_bad_files(tmp_path, capsys, files, name):
    """eval-nav --checkpoint (navigation) or --loco-policy (π_loco) of a bad file: status 2, one line."""
    pytest.importorskip("mujoco")
    bad = str(files[name])
    common = ["--layouts", "1", "--episodes", "1", "--families", "islands", "--quiet", "--out", str(tmp_path)]
    assert bad in _go2(["eval-nav", "--checkpoint", bad, *common], capsys)
    if name != "pi_loco":
        assert bad in _go2(
            ["eval-nav", "--checkpoint", "shipped:active", "--loco-policy", bad, *common], capsys
        )


@pytest.mark.parametrize("name", ["empty", "truncated", "flipped", "good", "pi_loco"])
def test_leap_go2_train_loco_bad_checkpoint(tmp_path, capsys, files, name):
    """train-loco resuming a bad or foreign <out>/checkpoint.pt: status 2, one line, nothing trained;
    a stale temporary file in <out> is removed first."""
    pytest.importorskip("mujoco")
    out = tmp_path / "run"
    out.mkdir()
    shutil.copy(files[name], out / "checkpoint.pt")
    stale = out / ".checkpoint.pt.deadbeef.tmp"
    stale.write_bytes(b"half")
    line = _go2(["train-loco", "--preset", "smoke", "--out", str(out)], capsys)
    assert str(out / "checkpoint.pt") in line
    assert not stale.exists() and not (out / "train_log.jsonl").exists() and not (out / "policy.pt").exists()
