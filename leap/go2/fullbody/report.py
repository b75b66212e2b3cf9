"""Table II of the full-body evaluation (§12): statistics per variant and family, the Markdown tables,
and the output files (``table.md``, ``results.json``)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from leap.go2.fullbody.body import standing_base_height
from leap.go2.fullbody.env import LocoPolicy
from leap.go2.fullbody.protocol import FullBodyEvalConfig
from leap.learn.evaluate.report import json_safe, mean_std, row_label, row_order, runs_json


def summarize_fullbody(episodes: Sequence[dict], families: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Table II statistics per row (variant) and family (§12).

    Per seed and family: success, fall and timeout % over that family's episodes and the median time
    to goal [s] over its successful episodes. Per seed, "mean": the mean of the family rates, and the
    median time to goal over all the seed's successful episodes. Per row: mean and population std
    over seeds of each rate, and the mean over seeds of the medians (seeds with a success only, as
    the paper's "median time to goal over successful episodes, averaged over seeds").

    Returns:
        ``{row: {"seeds": [...], "episodes": count, "families": {family | "mean": {"success": (m, s),
        "fall": (m, s), "timeout": (m, s), "median_time_to_goal": float | None}}}}``, rates in %.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in row_order([e["method"] for e in episodes]):
        mine = [e for e in episodes if e["method"] == name]
        seeds = sorted(set(e["seed"] for e in mine))
        per: dict[str, dict[str, list]] = {
            g: {"success": [], "fall": [], "timeout": [], "ttg": []} for g in (*families, "mean")
        }
        for seed in seeds:
            eps = [e for e in mine if e["seed"] == seed]
            rates = {}
            for fam in families:
                fe = [e for e in eps if e["family"] == fam]
                if not fe:
                    raise ValueError(f"row {name!r} seed {seed} has no episode on family {fam!r}")
                rates[fam] = {
                    k: 100.0 * sum(e[k] for e in fe) / len(fe) for k in ("success", "fall", "timeout")
                }
                times = [e["time_to_goal"] for e in fe if e["success"]]
                for k, v in rates[fam].items():
                    per[fam][k].append(v)
                if times:
                    per[fam]["ttg"].append(float(np.median(times)))
            for k in ("success", "fall", "timeout"):
                per["mean"][k].append(float(np.mean([rates[f][k] for f in families])))
            times = [e["time_to_goal"] for e in eps if e["success"]]
            if times:
                per["mean"]["ttg"].append(float(np.median(times)))
        out[name] = {
            "seeds": seeds,
            "episodes": len(mine),
            "families": {
                g: {
                    **{k: mean_std(per[g][k]) for k in ("success", "fall", "timeout")},
                    "median_time_to_goal": float(np.mean(per[g]["ttg"])) if per[g]["ttg"] else None,
                }
                for g in (*families, "mean")
            },
        }
    return out


def robustness_table(summaries: Sequence[tuple[float, dict[str, dict[str, Any]]]]) -> str:
    """Success against spawn distance (the Fig. 5 protocol, full body): one row per difficulty d, one
    column per variant, each cell the mean over families ``success (fall / timeout)`` in %.

    Args:
        summaries: ``(d, summarize_fullbody(...))`` per difficulty, in the order to print.
    """
    if not summaries:
        raise ValueError("summaries must hold at least one (difficulty, summary) pair")
    names = list(summaries[0][1])
    lines = [
        "Full-body success against spawn distance d: mean over families, success % (fall % / timeout %).",
        "",
        "| d | " + " | ".join(row_label(n) for n in names) + " |",
        "|---|" + ":---:|" * len(names),
    ]
    for d, summary in summaries:
        if list(summary) != names:
            raise ValueError(
                f"every difficulty needs the same variants {names}, d = {d:g} has {list(summary)}"
            )
        cells = []
        for n in names:
            m = summary[n]["families"]["mean"]
            cells.append(f"{m['success'][0]:.0f} ({m['fall'][0]:.0f} / {m['timeout'][0]:.0f})")
        lines.append(f"| {d:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table(
    summary: dict[str, dict[str, Any]], families: Sequence[str], *, config: FullBodyEvalConfig | None = None
) -> str:
    """Table II in Markdown: success % (mean ± std over seeds) with the median time to goal [s] in
    parentheses, per family (rows) and variant (columns), then the fall and timeout rates."""
    names = list(summary)
    lines = []
    if config is not None:
        seeds = ", ".join(f"{row_label(n)} {len(summary[n]['seeds'])}" for n in names)
        lines += [
            f"Full-body transfer (Go2 in MuJoCo): goal-reach success (%, mean ± std over seeds) and, in "
            f"parentheses, the median time to goal (s) over successful episodes, averaged over seeds; "
            f"{config.episodes} episodes on each of {config.layouts} held-out layouts per family at "
            f"d = {config.difficulty:g}. Seeds: {seeds}.",
            "",
        ]
    head = ["", *[row_label(n) for n in names]]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * len(names)) + "|")

    def ttg(v: float | None) -> str:
        return "—" if v is None else f"{v:.1f}"

    for g in (*families, "mean"):
        cells = []
        for n in names:
            st = summary[n]["families"][g]
            m, s = st["success"]
            cells.append(f"{m:.1f} ± {s:.1f} ({ttg(st['median_time_to_goal'])})")
        label = "*mean*" if g == "mean" else f"`{g}`"
        lines.append("| " + " | ".join([label, *cells]) + " |")
    lines += ["", "Fall % / timeout % (mean over seeds).", ""]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] + [":---:"] * len(names)) + "|")
    for g in (*families, "mean"):
        cells = [
            f"{summary[n]['families'][g]['fall'][0]:.1f} / {summary[n]['families'][g]['timeout'][0]:.1f}"
            for n in names
        ]
        label = "*mean*" if g == "mean" else f"`{g}`"
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(
    episodes: Sequence[dict],
    runs: Sequence[Any],
    config: FullBodyEvalConfig,
    loco: LocoPolicy,
    out_dir: str | os.PathLike,
) -> dict[str, Path]:
    """Write ``table.md`` (Table II) and ``results.json`` (settings, runs, summary, every episode)
    into ``out_dir`` atomically; return their paths."""
    from leap.learn.evaluate import heldout_seeds, write_text_atomic

    out = Path(out_dir)
    summary = summarize_fullbody(episodes, config.families)
    doc = {
        "protocol": "SPEC §12 full body (paper Table II)",
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "heldout_seeds": heldout_seeds(config.layouts),
        "loco_policy": loco.source,
        "loco_action_scale": loco.action_scale,
        "standing_base_height_m": standing_base_height(),
        "seeds_per_variant": {n: s["seeds"] for n, s in summary.items()},
        "runs": runs_json(runs),
        "summary": summary,
        "episodes": list(episodes),
    }
    return {
        "table": write_text_atomic(out / "table.md", markdown_table(summary, config.families, config=config)),
        "json": write_text_atomic(out / "results.json", json.dumps(json_safe(doc), indent=1) + "\n"),
    }
