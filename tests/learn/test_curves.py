"""The periodic validation of a training log: leap.learn.curves rows and table, the validation
panel of plot_training_curves and ``tools/training_curves.py --table``."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from leap.learn.curves import format_validation_table, std_error, validation_distances, validation_table
from leap.learn.figures import VALIDATION_PANEL, plot_training_curves, read_training_log, save_png

TOOL = Path(__file__).resolve().parents[2] / "tools" / "training_curves.py"

# Validation every 3rd iteration (steps 48, 96, 144); d = 1 is missing at step 144, sampled
# success only at step 48, timeout_step_share absent at step 32.
VAL = {
    48: {
        "val/d0.3/success": 0.5,
        "val/d0.3/fall": 0.25,
        "val/d0.3/timeout": 0.25,
        "val/d0.3/success_sampled": 0.375,
        "val/d1/success": 0.25,
        "val/d1/fall": 0.5,
        "val/d1/timeout": 0.25,
        "val/episodes": 16,
    },
    96: {
        "val/d0.3/success": 0.75,
        "val/d0.3/fall": 0.0,
        "val/d0.3/timeout": 0.25,
        "val/d1/success": 0.5,
        "val/d1/fall": 0.25,
        "val/d1/timeout": 0.25,
        "val/episodes": 16,
    },
    144: {"val/d0.3/success": 1.0, "val/d0.3/fall": 0.0, "val/d0.3/timeout": 0.0, "val/episodes": 16},
}


def _write_log(path: Path, *, validation: bool = True, iterations: int = 10) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    with open(path / "metrics.jsonl", "w") as f:
        for i in range(iterations):
            step = 16 * (i + 1)
            rec = {
                "step": step,
                "difficulty": 0.1 + 0.01 * i,
                "success_rate": 0.1 * i,
                "fall_rate": 0.05,
                "episode_return": float(i),
            }
            if validation:
                rec["action_std"] = 1.0 - 0.05 * i
                if step != 32:
                    rec["timeout_step_share"] = 0.2
                rec.update(VAL.get(step, {}))
            f.write(json.dumps(rec) + "\n")
    return path


def _load_tool():
    spec = importlib.util.spec_from_file_location("training_curves_tool", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_validation_table_rows(tmp_path):
    """validation_table returns one row per logged (step, d), with the logged values, None where absent."""
    log = read_training_log(_write_log(tmp_path))
    assert math.isnan(log["val/d0.3/success"][0])  # not logged on most iterations
    assert validation_distances(log) == ["0.3", "1"]
    rows = validation_table(log)
    assert [(r["step"], r["d"]) for r in rows] == [(48, 0.3), (48, 1.0), (96, 0.3), (96, 1.0), (144, 0.3)]
    assert rows[0] == {
        "step": 48,
        "d": 0.3,
        "success": 0.5,
        "fall": 0.25,
        "timeout": 0.25,
        "success_sampled": 0.375,
        "episodes": 16,
    }
    assert rows[3]["success"] == 0.5 and rows[3]["fall"] == 0.25 and rows[3]["success_sampled"] is None
    assert rows[4]["success"] == 1.0 and rows[4]["episodes"] == 16
    # steps pick the nearest validated step (earlier on a tie), each once
    assert [(r["step"], r["d"]) for r in validation_table(log, steps=[100, 140, 150])] == [
        (96, 0.3),
        (96, 1.0),
        (144, 0.3),
    ]
    assert [r["step"] for r in validation_table(log, steps=[72])] == [48, 48]
    assert validation_table(read_training_log(_write_log(tmp_path / "plain", validation=False))) == []


def test_validation_table_nan_gaps_and_errors():
    """NaN entries (TensorBoard-read or explicit) are gaps; a missing episode count gives None."""
    nan = math.nan
    log = {
        "step": [1.0, 2.0, 3.0, 4.0],
        "val/d0.5/success": [nan, 0.2, nan, 0.6],
        "val/d0.5/fall": [nan, nan, nan, 0.1],
        "val/dfoo/success": [1.0, 1.0, 1.0, 1.0],  # not a distance: ignored
    }
    assert validation_distances(log) == ["0.5"]
    rows = validation_table(log)
    assert [(r["step"], r["success"], r["fall"], r["episodes"]) for r in rows] == [
        (2, 0.2, None, None),
        (4, 0.6, 0.1, None),
    ]
    assert validation_table({"step": [1.0], "x": [0.0]}, steps=[1]) == []
    with pytest.raises(ValueError, match="step"):
        validation_table({"val/d1/success": [1.0]})
    with pytest.raises(ValueError, match=r"val/d0\.5/success"):
        validation_table({"step": [1.0], "val/d0.5/success": [0.1, 0.2]})


def test_format_validation_table():
    """The markdown table holds success % ± sqrt(p(1-p)/n) per d, – for a d not validated at a step."""
    assert std_error(0.5, 16) == 0.125 and math.isnan(std_error(0.5, None)) and math.isnan(std_error(0.5, 0))
    rows = [
        {"step": 1000, "d": 0.3, "success": 0.5, "episodes": 16},
        {"step": 1000, "d": 1.0, "success": 0.25, "episodes": 16},
        {"step": 2000, "d": 0.3, "success": 1.0, "episodes": None},
    ]
    assert format_validation_table(rows).splitlines() == [
        "| env steps | success % at d = 0.3 | success % at d = 1 |",
        "|---:|---:|---:|",
        "| 1,000 | 50.0 ± 12.5 | 25.0 ± 10.8 |",
        "| 2,000 | 100.0 | – |",
    ]
    assert format_validation_table([]) == "(no validation logged)\n"


def _titles(fig):
    return [ax.get_title() for ax in fig.axes if ax.axison]


def test_curves_with_validation_render(tmp_path):
    """A log with validation every 3rd iteration draws the validation panel (the logged points joined
    across the NaN gaps, ±1 s.e. band) beside the difficulty, plus action σ and timeout share."""
    log = read_training_log(_write_log(tmp_path / "a"))
    plain = read_training_log(_write_log(tmp_path / "b", validation=False))
    fig = plot_training_curves({"active": log, "passive": plain}, title="t", smooth=3)
    visible = [ax for ax in fig.axes if ax.axison]
    assert len(visible) == 7
    assert visible[1].get_title() == VALIDATION_PANEL  # same row as the difficulty
    assert visible[0].get_ylabel().startswith("curriculum difficulty")
    lines = visible[1].get_lines()
    assert len(lines) == 2  # d = 0.3 and d = 1 of the one run with validation
    np.testing.assert_allclose(lines[0].get_xdata(), [0.048, 0.096, 0.144])  # k steps
    np.testing.assert_allclose(lines[0].get_ydata(), [0.5, 0.75, 1.0])
    np.testing.assert_allclose(lines[1].get_ydata(), [0.25, 0.5])
    assert lines[0].get_linestyle() != lines[1].get_linestyle()
    assert lines[0].get_marker() != "None"
    assert len(visible[1].collections) == 2  # the s.e. bands
    ylabels = [ax.get_ylabel() for ax in visible]
    assert any(y.startswith("action σ") for y in ylabels) and any("timed-out" in y for y in ylabels)
    assert save_png(fig, tmp_path / "curves.png").stat().st_size > 0


def test_curves_without_validation_unchanged(tmp_path):
    """Runs without validation or the new scalars draw the four panels in 2 × 2, as before."""
    log = read_training_log(_write_log(tmp_path, validation=False))
    fig = plot_training_curves({"passive": log, "other": {"step": [0.0, 1.0]}})
    assert len(fig.axes) == 4 and all(ax.axison for ax in fig.axes)
    assert VALIDATION_PANEL not in _titles(fig)
    assert tuple(fig.get_size_inches()) == (11.0, 6.5)
    assert save_png(fig, tmp_path / "curves.png").stat().st_size > 0


def test_tool_table(tmp_path, capsys):
    """tools/training_curves.py --table prints each run's validation table (and --out still draws)."""
    tool = _load_tool()
    a, b = _write_log(tmp_path / "a"), _write_log(tmp_path / "b", validation=False)
    out = tmp_path / "curves.png"
    assert tool.main(["--run", f"active={a}", "--run", f"passive={b}", "--table", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.stat().st_size > 0
    assert "### active" in text and "### passive" in text
    assert "| env steps | success % at d = 0.3 | success % at d = 1 |" in text
    assert "| 48 | 50.0 ± 12.5 | 25.0 ± 10.8 |" in text
    assert "| 96 | 75.0 ± 10.8 | 50.0 ± 12.5 |" in text
    assert "| 144 | 100.0 ± 0.0 | – |" in text
    assert text.split("### passive")[1].strip().startswith("(no validation logged)")
    assert tool.main(["--run", f"active={a}", "--table", "--table-steps", "100"]) == 0
    text = capsys.readouterr().out
    assert "| 96 |" in text and "| 48 |" not in text and "| 144 |" not in text
    with pytest.raises(SystemExit):
        tool.main(["--run", f"active={a}"])  # neither --out nor --table
