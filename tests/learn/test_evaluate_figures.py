"""The figures and reporting details of ``leap-eval``: the gaze figure's shared colour
scale and Table I panel order, the robustness band's label, the episode strip's colourbars, the
failure table's footnote and the per-batch progress lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leap import constants as C
from leap.learn import evaluate as ev
from leap.learn import figures
from leap.learn.evaluate.protocol import batch_progress
from leap.learn.evaluate.report import FAILURE_FOOTNOTE, robustness_counts


def _density(peak: tuple[int, int], spread: float) -> np.ndarray:
    d = np.full((ev.TILT_BINS, ev.PAN_BINS), spread)
    d[peak] += 1.0
    return d / d.sum()


def _images(fig):
    return [im for ax in fig.axes for im in ax.get_images()]


def test_gaze_panels_share_one_colour_scale_in_table_order():
    """One colour scale (vmin, vmax) for every panel, one colourbar, panels in Table I order."""
    dens = {
        "sweep": _density((12, 3), 0.01),
        "active": _density((8, 17), 0.0),
        "passive": _density((12, 17), 0.0),
    }
    fig = figures.gaze_figure(dens, {})
    panels = [ax for ax in fig.axes if ax.get_images()]
    assert [ax.get_title().split()[0] for ax in panels] == ["passive", "sweep", "active"]
    scales = {(im.norm.vmin, im.norm.vmax) for im in _images(fig)}
    assert len(scales) == 1
    assert scales.pop() == (0.0, pytest.approx(max(float(d.max()) for d in dens.values())))
    colorbars = [ax for ax in fig.axes if ax not in panels]
    assert len(colorbars) == 1


def test_gaze_title_fits_with_one_policy(tmp_path):
    """With one panel the figure is wide enough for the title (it is not clipped by the canvas)."""
    from types import SimpleNamespace

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    trace = SimpleNamespace(family="decoys", layout=C.HELDOUT_SEED_OFFSET, episode=0, pan=[0.0], tilt=[0.0])
    fig = figures.gaze_figure({"active": _density((12, 17), 0.0)}, {"active": trace})
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    box = fig._suptitle.get_window_extent(canvas.get_renderer())
    assert box.x0 >= 0 and box.x1 <= fig.bbox.width


def _rob_summary(success: float, std: float = 0.0):
    return {
        d: {"success": (success, std), "fall": (100 - success, std), "timeout": (0.0, 0.0)}
        for d in (0.1, 0.5)
    }


def test_robustness_with_one_seed_is_labelled_and_banded_by_the_standard_error():
    """One seed: '± 1 s.e. over n episodes per point', band ± sqrt(p(1-p)/n), n in the legend."""
    label = figures.robustness_band_label({"active": (1, 8)})
    assert label == "success rate, ± 1 s.e. over n = 8 episodes per point"
    assert "std" not in label
    fig = figures.robustness_figure({"active": _rob_summary(25.0)}, counts={"active": (1, 8)})
    assert label in fig._suptitle.get_text()
    ax = fig.axes[0]
    assert ax.get_legend().get_texts()[0].get_text() == "active (n = 8)"
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    se = 100 * math.sqrt(0.25 * 0.75 / 8)
    assert band.max() == pytest.approx(25.0 + se) and band.min() == pytest.approx(25.0 - se)


def test_robustness_with_several_seeds_says_mean_and_std_over_k_seeds():
    label = figures.robustness_band_label({"active": (3, 4), "sweep": (3, 4)})
    assert label.startswith("mean ± std over k = 3 seeds") and "n = 4" in label
    fig = figures.robustness_figure({"active": _rob_summary(50.0, 10.0)}, counts={"active": (3, 4)})
    band = fig.axes[0].collections[0].get_paths()[0].vertices[:, 1]
    assert band.max() == pytest.approx(60.0) and band.min() == pytest.approx(40.0)
    assert "3 seeds × n = 4" in fig.axes[0].get_legend().get_texts()[0].get_text()


def test_robustness_counts_seeds_and_episodes_per_point():
    eps = [
        {"method": "active", "seed": s, "difficulty": d, "success": True, "fall": False, "timeout": False}
        for s in (0, 1)
        for d in (0.1, 0.2)
        for _ in range(3)
    ]
    assert robustness_counts(eps) == {"active": (2, 3)}
    assert robustness_counts([e for e in eps if e["seed"] == 0]) == {"active": (1, 3)}


def test_failure_table_says_out_of_tile_is_a_subset_of_fall():
    eps = [
        {
            "method": "active",
            "seed": 0,
            "family": "decoys",
            "success": False,
            "fall": True,
            "timeout": False,
            "out_of_tile": True,
            "time_to_goal": None,
        }
    ]
    table = ev.markdown_table(ev.summarize(eps, ["decoys"]), ["decoys"])
    assert "| out of tile (⊂ fall) |" in table
    lines = table.splitlines()
    head = next(i for i, line in enumerate(lines) if "out of tile (⊂ fall)" in line)
    after = lines[head + 3 :]
    assert after[0] == "" and after[1] == FAILURE_FOOTNOTE
    assert "subset of *fall*" in FAILURE_FOOTNOTE and "100 %" in FAILURE_FOOTNOTE


def test_batch_progress_line_format(monkeypatch):
    import leap.learn.evaluate.protocol as P

    clock = iter([100.0, 145.2])
    monkeypatch.setattr(P.time, "monotonic", lambda: next(clock))
    lines: list[str] = []
    on_batch = batch_progress(lines.append, "active")
    on_batch(3, 8, 120, 320)
    assert lines == ["leap-eval: active: batch 3/8 done (120/320 episodes, 45 s)"]
    assert batch_progress(None, "active") is None


@pytest.mark.usefixtures("single_thread", "heldout_tile_cache")
def test_evaluate_reports_one_line_per_finished_batch():
    """Each run and protocol reports every finished batch (3 + 1 batches of ≤ 2 episodes here)."""
    runs = ev.planner_runs(["passive"], [0], camera=(8, 6))
    cfg = ev.EvalConfig(
        families=("decoys",),
        layouts=3,
        episodes=2,
        difficulty=0.1,
        robustness=(0.1, 0.2),
        robustness_layouts=1,
        robustness_episodes=1,
        rollout_episodes=1,
        batch_size=2,
        backend="numpy",
        max_steps=5,
    )
    lines: list[str] = []
    ev.evaluate(runs, cfg, progress=lines.append)
    batches = [line for line in lines if " done (" in line]
    assert [line.split(" (")[0] for line in batches] == [
        "leap-eval: planner-passive seed 0: main: batch 1/3 done",
        "leap-eval: planner-passive seed 0: main: batch 2/3 done",
        "leap-eval: planner-passive seed 0: main: batch 3/3 done",
        "leap-eval: planner-passive seed 0: robustness: batch 1/1 done",
    ]
    assert "(6/6 episodes, " in batches[2] and "(2/2 episodes, " in batches[3]
