"""Merging evaluation shards (``leap-eval --merge``): one protocol run in several pieces.

The main protocol of four variants × several training seeds is hours of CPU time and more than one
10-minute GPU slice; each piece (a checkpoint, a variant, a seed) can run as its own ``leap-eval``
into its own directory, on any machine. :func:`merge_results` joins their ``results.json`` into the
document one invocation over all the runs would have written, and :func:`write_merged` writes the
table, the JSON and the figures that can be drawn from it (Table I, Fig. 5 robustness, Fig. 6 gaze).
Fig. 4 (rollouts) and the episode strip need per-step traces and tiles that the JSON does not hold:
they stay in the shard that ran the row they show.

Shards must share the protocol (:data:`PROTOCOL_FIELDS`: families, layouts, episodes, spawn
distances, eval seed, step cap); device, backend and batch size may differ (they change which
randomized episodes run, not the protocol). A (row, seed) may appear in one shard only.
"""

from __future__ import annotations

import gzip
import json
import os
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from leap._io import write_text_atomic
from leap.learn.evaluate.episodes import GazeHistogram
from leap.learn.evaluate.protocol import EvalConfig, heldout_seeds
from leap.learn.evaluate.report import (
    json_safe,
    markdown_table,
    robustness_counts,
    row_order,
    summarize,
    summarize_robustness,
)

__all__ = ["PROTOCOL_FIELDS", "load_results", "merge_results", "write_merged"]

PROTOCOL_FIELDS = (
    "families",
    "layouts",
    "episodes",
    "difficulty",
    "robustness",
    "robustness_layouts",
    "robustness_episodes",
    "eval_seed",
    "max_steps",
)
"""Config fields every merged shard must agree on (the protocol; the rest only say how it ran)."""


def load_results(path: str | os.PathLike) -> dict[str, Any]:
    """A ``leap-eval`` results document: ``path`` is its output directory (``results.json`` in it) or
    the file itself (``.json`` or gzip-compressed ``.json.gz``)."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.json"
    if not p.is_file():
        raise FileNotFoundError(f"no leap-eval results at {path} (a --out directory or its results.json)")
    opener = gzip.open if p.suffix == ".gz" else open
    try:
        with opener(p, "rt", encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{p}: not a readable leap-eval results file ({e})") from e
    missing = [k for k in ("config", "runs", "episodes", "robustness_episodes", "gaze_dwell") if k not in doc]
    if missing:
        raise ValueError(f"{p}: not a leap-eval results file (missing {', '.join(missing)})")
    return doc


def _config(doc: dict[str, Any]) -> EvalConfig:
    fields = EvalConfig.__dataclass_fields__
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["config"].items() if k in fields}
    return EvalConfig(**kw)


def merge_results(docs: Sequence[dict[str, Any]], sources: Sequence[str] | None = None) -> dict[str, Any]:
    """Join results documents of one protocol into one (module docstring).

    Args:
        docs: Documents of :func:`load_results`, at least one.
        sources: A name per document for the error messages and ``merged_from`` (default: #k).

    Returns:
        The merged document: the first shard's config, every run, episode and robustness episode in
        shard order, summaries recomputed over all of them, gaze dwell counts summed per row, each
        row's traced gaze episode from the first shard holding it, and ``merged_from``.
    """
    if not docs:
        raise ValueError("give at least one results file to merge")
    names = list(sources) if sources is not None else [f"#{k}" for k in range(len(docs))]
    if len(names) != len(docs):
        raise ValueError(f"sources must name each of the {len(docs)} documents, got {len(names)}")
    base = docs[0]["config"]
    for doc, name in zip(docs[1:], names[1:], strict=True):
        for k in PROTOCOL_FIELDS:
            if doc["config"].get(k) != base.get(k):
                raise ValueError(
                    f"{name}: config {k} = {doc['config'].get(k)!r} differs from {names[0]}'s "
                    f"{base.get(k)!r}; only shards of one protocol merge"
                )
    seen: dict[tuple[str, int], str] = {}
    for doc, name in zip(docs, names, strict=True):
        for r in doc["runs"]:
            key = (r["name"], r["seed"])
            if key in seen:
                raise ValueError(f"{name}: row {key[0]!r} seed {key[1]} is also in {seen[key]}")
            seen[key] = name
    cfg = _config(docs[0])
    episodes = [e for d in docs for e in d["episodes"]]
    robustness = [e for d in docs for e in d["robustness_episodes"]]
    dwell: dict[str, dict[str, Any]] = {}
    traces: dict[str, Any] = {}
    for d in docs:
        for n, h in d["gaze_dwell"].items():
            if n in dwell:
                counts = np.asarray(dwell[n]["counts_tilt_by_pan"]) + np.asarray(h["counts_tilt_by_pan"])
                dwell[n] = {**dwell[n], "counts_tilt_by_pan": counts.tolist()}
            else:
                dwell[n] = h
        for n, tr in d.get("gaze_trace", {}).items():
            traces.setdefault(n, tr)
    doc = {
        "protocol": docs[0].get("protocol", "SPEC §12"),
        "config": base,
        "heldout_seeds": heldout_seeds(cfg.layouts),
        "runs": [r for d in docs for r in d["runs"]],
        "summary": summarize(episodes, cfg.families),
        "robustness_summary": {
            n: {str(k): v for k, v in s.items()} for n, s in summarize_robustness(robustness).items()
        },
        "gaze_dwell": dwell,
        "gaze_trace": traces,
        "episodes": episodes,
        "robustness_episodes": robustness,
        "merged_from": [{"source": n, "config": d["config"]} for d, n in zip(docs, names, strict=True)],
    }
    return json_safe(doc)


def write_merged(paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike) -> dict[str, Path]:
    """Merge the results at ``paths`` (:func:`load_results`) and write ``table.md``,
    ``results.json``, ``robustness.png`` (when the shards ran the sweep) and ``gaze.png`` into
    ``out_dir``; returns their paths."""
    from leap.learn import figures

    docs = [load_results(p) for p in paths]
    doc = merge_results(docs, [str(p) for p in paths])
    cfg = _config(doc)
    out = Path(out_dir)
    table = markdown_table(doc["summary"], cfg.families, config=cfg)
    written = {
        "table": write_text_atomic(out / "table.md", table),
        "json": write_text_atomic(out / "results.json", json.dumps(doc, indent=1) + "\n"),
    }
    if doc["robustness_episodes"]:
        written["robustness"] = figures.plot_robustness(
            summarize_robustness(doc["robustness_episodes"]),
            out / "robustness.png",
            counts=robustness_counts(doc["robustness_episodes"]),
        )
    # Fig. 6 panels in Table I order
    dwell = doc["gaze_dwell"]
    densities = {
        n: GazeHistogram.from_counts(dwell[n]["counts_tilt_by_pan"]).density() for n in row_order(dwell)
    }
    # each trace: family, layout, episode, pan, tilt (what plot_gaze reads of an EpisodeTrace)
    traces = {n: SimpleNamespace(**t) for n, t in doc["gaze_trace"].items()}
    if densities:
        written["gaze"] = figures.plot_gaze(densities, traces, out / "gaze.png")
    return written
