"""Summaries and outputs of an evaluation (SPEC §12): Table I and Fig. 5 statistics, the Markdown
table, the JSON document and the files of ``leap-eval --out``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from leap._io import write_text_atomic
from leap.learn.evaluate.protocol import EvalConfig, EvalResult, heldout_seeds
from leap.learn.evaluate.runs import SAMPLED_SUFFIX, Run
from leap.learn.planner import PLANNER_PREFIX
from leap.learn.policy import VARIANTS

"""Row order of the paper's Table I (§11)."""

FAILURE_FOOTNOTE = (
    "*Out of tile* (⊂ fall) counts the falls into the tile's border band or beyond: a subset of "
    "*fall*, so a row's columns can sum past 100 %."
)
"""The line under the failure table of :func:`markdown_table`."""

_SHOWN = ("active", f"active{SAMPLED_SUFFIX}", "gt", f"gt{SAMPLED_SUFFIX}")
"""Rows Fig. 4 and the episode strip prefer, in order (then the planner's active gaze, else the first)."""


# -- summaries ------------------------------------------------------------------------------------
def row_order(names: Sequence[str]) -> list[str]:
    """The distinct row (method) names of ``names`` in Table I order: passive, sweep, active, gt (each
    ``<variant>+sampled`` row right after its mean row), then the planner rows in the same gaze order,
    then any other name (alphabetically). Every table of ``leap-eval``, ``leap-eval --merge``, the
    figures and ``leap-go2 eval-nav`` lists its rows in this order."""

    def key(name: str) -> tuple[int, int, str, int]:
        sampled = name.endswith(SAMPLED_SUFFIX)
        unsuffixed = name[: -len(SAMPLED_SUFFIX)] if sampled else name
        planner = unsuffixed.startswith(PLANNER_PREFIX)
        base = unsuffixed[len(PLANNER_PREFIX) :] if planner else unsuffixed
        idx = VARIANTS.index(base) if base in VARIANTS else len(VARIANTS)
        return (int(planner), idx, unsuffixed, int(sampled))

    return sorted(set(names), key=key)


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population standard deviation (ddof = 0, NumPy's default) over seeds."""
    v = np.asarray(values, np.float64)
    return float(v.mean()), float(v.std())


def summarize(episodes: Sequence[dict], families: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Table I statistics per row (§12).

    Per seed: success % per family (over its layouts × episodes) and the mean over families; fall,
    timeout and out-of-tile % and the median time to goal [s] over that seed's successful
    episodes (all families). Per row: mean and std over seeds of each.

    Args:
        episodes: Outcome dicts of :func:`run_episodes`.
        families: Column order.

    Returns:
        ``{row: {"seeds": [...], "success": {family|"mean": (mean, std)}, "fall": (m, s),
        "timeout": (m, s), "out_of_tile": (m, s), "median_time_to_goal": (m, s) or None,
        "episodes": count, "per_seed": {seed: {...}}}}``; rates in %.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        per_seed: dict[int, dict[str, Any]] = {}
        for seed in sorted(set(e["seed"] for e in mine)):
            eps = [e for e in mine if e["seed"] == seed]
            fam_rate = {}
            for fam in families:
                fe = [e for e in eps if e["family"] == fam]
                if not fe:
                    raise ValueError(f"row {name!r} seed {seed} has no episode on family {fam!r}")
                fam_rate[fam] = 100.0 * sum(e["success"] for e in fe) / len(fe)
            times = [e["time_to_goal"] for e in eps if e["success"]]
            per_seed[seed] = {
                "success": {**fam_rate, "mean": float(np.mean([fam_rate[f] for f in families]))},
                "fall": 100.0 * sum(e["fall"] for e in eps) / len(eps),
                "timeout": 100.0 * sum(e["timeout"] for e in eps) / len(eps),
                "out_of_tile": 100.0 * sum(e["out_of_tile"] for e in eps) / len(eps),
                "median_time_to_goal": float(np.median(times)) if times else None,
                "episodes": len(eps),
            }
        seeds = list(per_seed)
        stats: dict[str, Any] = {
            "seeds": seeds,
            "per_seed": per_seed,
            "episodes": len(mine),
            "success": {k: mean_std([per_seed[s]["success"][k] for s in seeds]) for k in (*families, "mean")},
        }
        for k in ("fall", "timeout", "out_of_tile"):
            stats[k] = mean_std([per_seed[s][k] for s in seeds])
        times = [
            per_seed[s]["median_time_to_goal"]
            for s in seeds
            if per_seed[s]["median_time_to_goal"] is not None
        ]
        stats["median_time_to_goal"] = mean_std(times) if times else None
        out[name] = stats
    return out


def summarize_robustness(episodes: Sequence[dict]) -> dict[str, dict[float, dict[str, tuple[float, float]]]]:
    """Fig. 5 statistics: per row and spawn distance d, success / fall / timeout % (mean, std over seeds)."""
    out: dict[str, dict[float, dict[str, tuple[float, float]]]] = {}
    for name in row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        out[name] = {}
        for d in sorted(set(e["difficulty"] for e in mine)):
            at = [e for e in mine if e["difficulty"] == d]
            seeds = sorted(set(e["seed"] for e in at))
            rates = {
                k: mean_std([100.0 * np.mean([e[k] for e in at if e["seed"] == s]) for s in seeds])
                for k in ("success", "fall", "timeout")
            }
            out[name][d] = rates
    return out


def robustness_counts(episodes: Sequence[dict]) -> dict[str, tuple[int, int]]:
    """What each Fig. 5 point of a row rests on: ``{row: (seeds k, episodes n per point and seed)}``
    (n: the fewest episodes of any (d, seed) of the row; they are equal in a ``leap-eval`` sweep)."""
    out: dict[str, tuple[int, int]] = {}
    for name in row_order([e["method"] for e in episodes]):
        per: dict[tuple[float, int], int] = {}
        for e in episodes:
            if e["method"] == name:
                key = (e["difficulty"], e["seed"])
                per[key] = per.get(key, 0) + 1
        out[name] = (len({s for _, s in per}), min(per.values()))
    return out


def _pm(ms: tuple[float, float] | None, digits: int = 1) -> str:
    return "—" if ms is None else f"{ms[0]:.{digits}f} ± {ms[1]:.{digits}f}"


def row_label(name: str) -> str:
    """The table label of a run: the variant's display name, or the scripted planner's name."""
    labels = {"passive": "Passive", "sweep": "Sweep", "active": "Active (**LEAP**)", "gt": "GT (oracle)"}
    if name.startswith(PLANNER_PREFIX):
        return f"`{name}` (scripted baseline)"
    if name.endswith(SAMPLED_SUFFIX):
        base = name[: -len(SAMPLED_SUFFIX)]
        return f"{labels.get(base, base)}, sampled actions"
    return labels.get(name, name)


def markdown_table(
    summary: dict[str, dict[str, Any]], families: Sequence[str], *, config: EvalConfig | None = None
) -> str:
    """Table I in Markdown: success % (mean ± std over seeds) per family and mean, then the
    fall / timeout / out-of-tile rates and the median time to goal of each row."""
    lines = []
    if config is not None:
        lines.append(
            f"Goal-reach success (%) on held-out layouts: mean ± std over seeds; per seed, "
            f"{config.episodes} randomized episodes on each of {config.layouts} layouts per family "
            f"at d = {config.difficulty:g}."
        )
        lines.append("")
    head = ["", *[f"`{f}`" for f in families], "*mean*", "seeds"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * (len(head) - 1)) + "|")
    for name, st in summary.items():
        cells = [
            row_label(name),
            *[_pm(st["success"][f]) for f in families],
            _pm(st["success"]["mean"]),
            str(len(st["seeds"])),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Failure modes (% of all episodes) and median time to goal (s, successful episodes; "
        "mean ± std over seeds of the per-seed median).",
        "",
    ]
    lines.append("| | fall | timeout | out of tile (⊂ fall) | median time to goal (s) | episodes |")
    lines.append("|---|:---:|:---:|:---:|:---:|:---:|")
    for name, st in summary.items():
        lines.append(
            f"| {row_label(name)} | {_pm(st['fall'])} | {_pm(st['timeout'])} | {_pm(st['out_of_tile'])} | "
            f"{_pm(st['median_time_to_goal'])} | {st['episodes']} |"
        )
    lines += [
        "",
        f"{FAILURE_FOOTNOTE}",
    ]
    if any(n.endswith(SAMPLED_SUFFIX) for n in summary):
        lines += [
            "",
            f"*Sampled actions* (`<variant>{SAMPLED_SUFFIX}` rows): actions drawn from the policy's "
            "Gaussian (mean + std · N(0, 1), as in training); the other checkpoint rows act with its "
            "mean (deployment). A mean row and its sampled row ran the same episodes (seeds, spawns).",
        ]
    if any(n.startswith(PLANNER_PREFIX) for n in summary):
        lines += [
            "",
            f"`{PLANNER_PREFIX}*` rows are the privileged scripted planner (it follows the true φ's "
            "waypoint chain); a pipeline check, not a LEAP result.",
        ]
    return "\n".join(lines) + "\n"


# -- output ---------------------------------------------------------------------------------------
def json_safe(x: Any) -> Any:
    """``x`` with tuple → list, keys → str and NaN/±inf → None (strict JSON; nested dicts and lists)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def runs_json(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """What a results file records of each evaluated run: name, seed, source, variant, action mode
    ('mean' or 'sample'; None for the scripted planner), tile resolution and image size."""
    return [
        {
            "name": r.name,
            "seed": r.seed,
            "source": r.source,
            "variant": r.variant.value,
            "action": None if r.source == "planner" else r.action,
            "resolution": r.resolution,
            "camera": [r.env.camera.width, r.env.camera.height],
        }
        for r in runs
    ]


def gaze_traces_json(result: EvalResult) -> dict[str, dict[str, Any]]:
    """The episode Fig. 6 overlays per row (the first family's first layout, episode 0): its
    family, layout, episode and per-step pan and tilt [rad] (what ``leap-eval --merge`` redraws)."""
    shared = (result.config.families[0], 0)
    return {
        n: {
            "family": tr.family,
            "layout": tr.layout,
            "episode": tr.episode,
            "pan": [round(float(v), 5) for v in tr.pan],
            "tilt": [round(float(v), 5) for v in tr.tilt],
        }
        for n, t in result.traces.items()
        if (tr := t.get(shared)) is not None
    }


def results_json(result: EvalResult, runs: Sequence[Run]) -> str:
    """The JSON document: settings, runs, summaries, gaze histograms and every episode's outcome.

    ``runs`` are the runs given to :func:`evaluate`; where set, ``result.runs`` (what it evaluated,
    sampled twins included) is recorded instead."""
    cfg = result.config
    runs = result.runs or runs
    doc = {
        "protocol": "SPEC §12",
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "heldout_seeds": heldout_seeds(cfg.layouts),
        "runs": runs_json(runs),
        "summary": summarize(result.episodes, cfg.families),
        "robustness_summary": {
            n: {str(d): v for d, v in s.items()} for n, s in summarize_robustness(result.robustness).items()
        },
        "gaze_dwell": {
            n: {
                "pan_range_deg": [-85, 85],
                "tilt_range_deg": [-60, 60],
                "counts_tilt_by_pan": h.counts.tolist(),
            }
            for n, h in result.gaze.items()
        },
        "gaze_trace": gaze_traces_json(result),
        "episodes": result.episodes,
        "robustness_episodes": result.robustness,
    }
    return json.dumps(json_safe(doc), indent=1, sort_keys=False) + "\n"


def write_outputs(result: EvalResult, runs: Sequence[Run], out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``table.md``, ``results.json`` and the figures into ``out_dir``; return their paths."""
    from leap.learn import figures

    out = Path(out_dir)
    cfg = result.config
    runs = result.runs or runs
    paths = {
        "table": write_text_atomic(
            out / "table.md",
            markdown_table(summarize(result.episodes, cfg.families), cfg.families, config=cfg),
        ),
        "json": write_text_atomic(out / "results.json", results_json(result, runs)),
    }
    if result.robustness:
        paths["robustness"] = figures.plot_robustness(
            summarize_robustness(result.robustness),
            out / "robustness.png",
            counts=robustness_counts(result.robustness),
        )
    shared = (cfg.families[0], 0)
    paths["gaze"] = figures.plot_gaze(
        {n: h.density() for n, h in result.gaze.items()},
        {n: t[shared] for n, t in result.traces.items() if shared in t},
        out / "gaze.png",
    )
    # Fig. 4 and the strip show one row: the learned gaze if present, else the planner's active gaze.
    shown = next(
        (n for n in (*_SHOWN, f"{PLANNER_PREFIX}active") if n in result.traces),
        next(iter(result.traces)),
    )
    run = next(r for r in runs if r.name == shown)
    tiles = result.tiles[run.resolution]
    layout_tiles = {fam: tiles[f * cfg.layouts] for f, fam in enumerate(cfg.families)}
    paths["rollouts"] = figures.plot_rollouts(
        layout_tiles, result.traces[shown], out / "rollouts.png", title=shown
    )
    paths["episode"] = figures.plot_episode_strip(
        result.traces[shown][shared],
        run,
        tiles[0],
        out / "episode.png",
        backend=cfg.backend if cfg.backend is not None else run.backend,
        title=shown,
    )
    return paths
