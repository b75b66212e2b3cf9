"""Smoke tests of ``leap-terrains`` with a tiny budget (one family, r = 0.1 m, low dpi)."""

from __future__ import annotations

import pytest

from leap.terrain.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def test_cli_writes_family_and_overview_pngs(tmp_path, capsys):
    """One family at r = 0.1 m: its PNG and the overview are written; a rerun reads the cache."""
    out, cache_dir = tmp_path / "figs", tmp_path / "cache"
    args = [
        "--families",
        "decoys",
        "--seed",
        "1",
        "--resolution",
        "0.1",
        "--out",
        str(out),
        "--cache-dir",
        str(cache_dir),
        "--dpi",
        "30",
        "--backend",
        "numpy",
    ]
    assert main(args) == 0
    for name in ("decoys.png", "overview.png"):
        assert (out / name).read_bytes()[:8] == PNG
    assert "decoys seed 1" in capsys.readouterr().out
    assert len(list(cache_dir.rglob("*.npz"))) == 1
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["decoys.png", "overview.png"]  # no temporaries left


def test_cli_no_cache(tmp_path, monkeypatch):
    """--no-cache solves afresh and writes nothing to the cache directory."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "cache"))
    args = [
        "--families",
        "bridges",
        "--resolution",
        "0.1",
        "--out",
        str(tmp_path),
        "--no-cache",
        "--dpi",
        "30",
    ]
    assert main(args) == 0
    assert (tmp_path / "bridges.png").is_file()
    assert not (tmp_path / "cache").exists()


def test_cli_help(capsys):
    """--help prints the usage and exits 0."""
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "leap-terrains" in capsys.readouterr().out


@pytest.mark.parametrize(
    "bad",
    [
        ["--families", "mesas"],
        ["--resolution", "0.03"],
        ["--seed", "-2"],
        ["--backend", "nope"],
        ["--dpi", "1"],
    ],
)
def test_cli_bad_arguments_exit_2(bad, tmp_path, capsys):
    """Bad arguments exit with status 2 and a message naming the flag, before solving anything."""
    with pytest.raises(SystemExit) as e:
        main([*bad, "--out", str(tmp_path / "x")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert bad[0] in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
