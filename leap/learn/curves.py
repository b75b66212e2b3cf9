"""The periodic fixed-difficulty validation of a ``leap-train`` log, as rows and as a markdown table.

Training logs, every few iterations, the outcome rates of validation episodes spawned at fixed
spawn distances d (fraction of the waypoint chain) under these scalar keys, with d written
``f"{d:g}"`` (``0.3``, ``1``):

* ``val/d{d}/success``, ``val/d{d}/fall``, ``val/d{d}/timeout``: rates in [0, 1] with the mean
  action;
* ``val/d{d}/success_sampled``: the same episodes' success rate with sampled actions (may be
  absent);
* ``val/episodes``: validation episodes per d.

On the other iterations these keys are missing, which :func:`leap.learn.figures.read_training_log`
returns as NaN. :func:`validation_table` picks out the logged points, :func:`format_validation_table`
writes them as a markdown table (success % ± one standard error per d), and
:func:`plot_training_curves <leap.learn.figures.plot_training_curves>` draws them.

No matplotlib and no torch here: a log is plain ``{name: [float, ...]}`` lists.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "VALIDATION_EPISODES",
    "format_validation_table",
    "std_error",
    "validation_distances",
    "validation_family_key",
    "validation_key",
    "validation_table",
]

VALIDATION_EPISODES = "val/episodes"
"""Log key of the number of validation episodes per spawn distance."""
_SUCCESS = re.compile(r"^val/d(?P<d>[^/]+)/success$")
_OUTCOMES = ("success", "fall", "timeout", "success_sampled", "fall_sampled", "timeout_sampled")


def validation_key(d: float | str, outcome: str) -> str:
    """Log key of one validation rate: ``validation_key(0.3, "fall") == "val/d0.3/fall"``.

    Args:
        d: Spawn distance (formatted with ``:g``) or its label as logged.
        outcome: ``"success"``, ``"fall"`` or ``"timeout"`` (mean action), or one of them with the
            suffix ``"_sampled"`` (sampled actions).
    """
    if outcome not in _OUTCOMES:
        raise ValueError(f"outcome must be one of {_OUTCOMES}, got {outcome!r}")
    label = d if isinstance(d, str) else f"{d:g}"
    return f"val/d{label}/{outcome}"


def validation_family_key(d: float | str, family: str) -> str:
    """Log key of one family's validation success rate (mean action):
    ``validation_family_key(0.3, "islands") == "val/d0.3/family/islands"``.

    Args:
        d: Spawn distance (formatted with ``:g``) or its label as logged.
        family: Terrain family name (``leap.constants.FAMILIES``).
    """
    label = d if isinstance(d, str) else f"{d:g}"
    return f"val/d{label}/family/{family}"


def validation_distances(log: Mapping[str, Any]) -> list[str]:
    """Labels of the spawn distances a log validated at (its ``val/d{d}/success`` keys), in
    increasing d; empty for a log without validation."""
    found = []
    for key in log:
        m = _SUCCESS.match(key)
        if m is not None:
            try:
                found.append((float(m["d"]), m["d"]))
            except ValueError:
                continue  # not a number: not a validation key of ours
    return [label for _, label in sorted(found)]


def std_error(p: float, n: float | None) -> float:
    """Standard error of a rate p measured over n episodes, sqrt(p (1 − p) / n); NaN when n is
    unknown (None, NaN or < 1)."""
    if n is None or not math.isfinite(n) or n < 1:
        return math.nan
    return math.sqrt(max(p * (1.0 - p), 0.0) / n)


def _finite(v: Any) -> float | None:
    return float(v) if v is not None and math.isfinite(float(v)) else None


def validation_table(log: Mapping[str, Sequence[float]], steps: Iterable[float] | None = None) -> list[dict]:
    """The validation points of one run, one row per (logged step, d), in step then d order.

    A point is logged where ``val/d{d}/success`` is finite; the other keys of the row are read at
    the same step.

    Args:
        log: A :func:`leap.learn.figures.read_training_log` result (``step`` and the scalars, one
            entry per iteration, NaN where a scalar was not logged).
        steps: Environment steps to keep (default: every validated step). Each picks the validated
            step nearest to it (the earlier one on a tie), so round numbers can be asked for; a
            step picked twice appears once.

    Returns:
        ``[{"step": int, "d": float, "success": float, "fall": float | None,
        "timeout": float | None, "success_sampled": float | None, "episodes": int | None}, ...]``;
        rates in [0, 1], None where that key was not logged at that step. Empty for a log without
        validation.

    Raises:
        ValueError: ``log`` has no ``step`` list, or a scalar list's length differs from it.
    """
    if "step" not in log:
        raise ValueError("log has no 'step' list")
    step_list = [float(s) for s in log["step"]]
    labels = validation_distances(log)
    keys = [validation_key(lb, o) for lb in labels for o in _OUTCOMES] + [VALIDATION_EPISODES]
    for key in keys:
        if key in log and len(log[key]) != len(step_list):
            raise ValueError(f"log[{key!r}] has {len(log[key])} entries, log['step'] has {len(step_list)}")

    def at(key: str, i: int) -> float | None:
        return _finite(log[key][i]) if key in log else None

    validated = [
        i
        for i in range(len(step_list))
        if any(at(validation_key(lb, "success"), i) is not None for lb in labels)
    ]
    if steps is not None and validated:
        picked = set()
        for s in steps:
            picked.add(min(validated, key=lambda i: (abs(step_list[i] - float(s)), step_list[i])))
        validated = sorted(picked)
    rows = []
    for i in validated:
        n = at(VALIDATION_EPISODES, i)
        for lb in labels:
            success = at(validation_key(lb, "success"), i)
            if success is None:
                continue
            rows.append(
                {
                    "step": int(step_list[i]),
                    "d": float(lb),
                    "success": success,
                    "fall": at(validation_key(lb, "fall"), i),
                    "timeout": at(validation_key(lb, "timeout"), i),
                    "success_sampled": at(validation_key(lb, "success_sampled"), i),
                    "episodes": None if n is None else round(n),
                }
            )
    return rows


def format_validation_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of :func:`validation_table` rows: one line per environment step, one
    column per d holding the success % ± one standard error (just the % where the episode count
    was not logged; ``–`` where that d was not validated at that step).

    Returns:
        The table (header, separator and one line per step, newline-terminated), or
        ``"(no validation logged)\\n"`` for no rows.
    """
    if not rows:
        return "(no validation logged)\n"
    ds = sorted({float(r["d"]) for r in rows})
    by_step: dict[int, dict[float, Mapping[str, Any]]] = {}
    for r in rows:
        by_step.setdefault(int(r["step"]), {})[float(r["d"])] = r
    lines = [
        "| env steps | " + " | ".join(f"success % at d = {d:g}" for d in ds) + " |",
        "|---:|" + "---:|" * len(ds),
    ]
    for step in sorted(by_step):
        cells = []
        for d in ds:
            r = by_step[step].get(d)
            if r is None:
                cells.append("–")
                continue
            p = float(r["success"])
            se = std_error(p, r.get("episodes"))
            cells.append(f"{100 * p:.1f}" if math.isnan(se) else f"{100 * p:.1f} ± {100 * se:.1f}")
        lines.append(f"| {step:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
