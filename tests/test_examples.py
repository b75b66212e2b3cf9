"""The tutorial's examples (``examples/0*.py``, docs/tutorial.md) run and write their figures.

Each script runs as a student would run it — its own process, ``--small`` (tiny sizes, CPU) — with
``--out`` in a temporary directory; it must exit 0, print the numbers it computes and write a
non-empty PNG — or, for the animation example (``07_video``), a non-empty GIF or MP4 (the suffix
follows the writer available). The tutorial must walk through every script and link its committed
figure.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("0*.py"))
TUTORIAL = ROOT / "docs" / "tutorial.md"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
VIDEOS = {"07_video"}
"""Examples that write an animation (GIF, or MP4 where ffmpeg is installed) instead of a PNG."""


def test_the_examples_exist():
    assert [p.stem[:2] for p in EXAMPLES] == ["01", "02", "03", "04", "05", "06", "07"], EXAMPLES


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_and_writes_its_figure(script: Path, tmp_path: Path):
    video = script.stem in VIDEOS
    out = tmp_path / ("x.gif" if video else "x.png")
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
        "LEAP_CACHE_DIR": str(tmp_path / "cache"),  # never the user's solved-tile cache
    }
    env.pop("LEAP_BACKEND", None)  # the scripts name their backends; the default must not matter
    proc = subprocess.run(
        [sys.executable, str(script), "--small", "--out", str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    if video:  # the writer picks the suffix: .mp4 with ffmpeg, else .gif
        written = [p for p in (out.with_suffix(".gif"), out.with_suffix(".mp4")) if p.is_file()]
        assert len(written) == 1, f"{script.name} wrote no animation next to {out}"
        out = written[0]
        assert out.stat().st_size > 1000, f"{script.name} wrote an empty animation {out}"
    else:
        assert out.is_file() and out.stat().st_size > 1000, f"{script.name} wrote no figure to {out}"
        assert out.read_bytes()[:8] == PNG_MAGIC
    assert f"wrote {out}" in proc.stdout
    assert len(proc.stdout.splitlines()) >= 3, f"{script.name} printed no numbers:\n{proc.stdout}"


def test_the_tutorial_walks_through_every_example_with_its_figure():
    text = TUTORIAL.read_text(encoding="utf-8")
    positions = []
    for script in EXAMPLES:
        assert f"examples/{script.name}" in text, f"docs/tutorial.md does not mention {script.name}"
        suffix, limit = (".gif", 500_000) if script.stem in VIDEOS else (".png", 200_000)
        figure = ROOT / "docs" / "tutorial" / f"{script.stem}{suffix}"
        assert f"(tutorial/{figure.name})" in text, f"docs/tutorial.md does not link {figure.name}"
        assert figure.is_file() and 0 < figure.stat().st_size < limit, figure
        positions.append(text.index(f"examples/{script.name}"))
    assert positions == sorted(positions), "the tutorial should take the examples in order"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/tutorial.md)" in readme
