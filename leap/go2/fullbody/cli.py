"""``leap-go2 eval-nav``'s work (:func:`main_eval_nav`): load the navigation policies and π_loco, run
the protocol (:mod:`.protocol`) and write its outputs (:mod:`.report`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from leap.go2.fullbody.env import LocoPolicy
from leap.go2.fullbody.protocol import FullBodyEvalConfig, evaluate_fullbody
from leap.go2.fullbody.report import summarize_fullbody, write_outputs


def main_eval_nav(
    *,
    checkpoints: Sequence[str],
    loco_policy: str | None,
    config: FullBodyEvalConfig,
    out: str | os.PathLike,
    quiet: bool = False,
) -> tuple[dict[str, dict[str, Any]], dict[str, Path]]:
    """``leap-go2 eval-nav``'s work: load the policies, run :func:`evaluate_fullbody`, write the outputs.

    Args:
        checkpoints: Navigation policy files or ``shipped:<variant>``; empty: every shipped policy.
        loco_policy: π_loco policy file; None: the shipped ``leap/go2/data/pi_loco.pt``.
        config: Protocol sizes.
        out: Output directory.
        quiet: No progress lines on stderr.

    Returns:
        ``(summary, paths)``.
    """
    from leap.learn.evaluate import load_policy_run, shipped_name, shipped_policies

    if not checkpoints:
        shipped = shipped_policies()
        if not shipped:
            raise ValueError("no --checkpoint given and this installation ships no navigation policies")
        order = {v: i for i, v in enumerate(("passive", "sweep", "active", "gt"))}
        checkpoints = [shipped_name(v) for v in sorted(shipped, key=lambda v: (order.get(v, 9), v))]
    runs = [load_policy_run(c, device=config.device) for c in checkpoints]
    loco = LocoPolicy.load(loco_policy)
    say = None if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    episodes = evaluate_fullbody(runs, config, loco=loco, progress=say)
    paths = write_outputs(episodes, runs, config, loco, out)
    return summarize_fullbody(episodes, config.families), paths
