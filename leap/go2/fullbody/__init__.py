"""Full-body navigation: the navigation policy, unchanged, steering the Go2 in MuJoCo (§12 "Full body",
paper Table II).

A :class:`FullBodyNavEnv` is a :class:`~leap.learn.env.NavEnv` whose body model is the Go2 walking
under π_loco instead of the §6 kinematic unicycle; the evaluation runs ``leap-eval``'s held-out
layouts, spawns, seeds and episode loop on it. Modules, one concern each (every public name is
re-exported here; ``leap-go2 eval-nav`` is :func:`main_eval_nav`):

* :mod:`.body` — the body frame (:func:`body_from_base`, :func:`standing_base_height`) and the level
  spawns (:func:`level_spawn`);
* :mod:`.observation` — π_loco's proprioception and its height scan from the fine belief map
  (:func:`scan_heights`);
* :mod:`.env` — :class:`LocoPolicy`, :class:`FullBodyNavEnv`, :func:`fall_cause`;
* :mod:`.protocol` — :class:`FullBodyEvalConfig`, :func:`run_layout` (one layout's batch through
  :func:`leap.learn.evaluate.run_batch`), :func:`evaluate_fullbody` (all layouts, optionally in
  worker processes);
* :mod:`.report` — :func:`summarize_fullbody`, :func:`markdown_table`, :func:`robustness_table`,
  :func:`write_outputs`;
* :mod:`.cli` — :func:`main_eval_nav`.
"""

from leap.go2.fullbody.body import (
    SPAWN_CLEARANCE,
    SPAWN_FOOTPRINT,
    SPAWN_LEVEL_TOLERANCE,
    SPAWN_SEARCH_RADIUS,
    base_from_body,
    body_from_base,
    level_spawn,
    square_offsets,
    standing_base_height,
)
from leap.go2.fullbody.cli import main_eval_nav
from leap.go2.fullbody.env import FullBodyNavEnv, LocoPolicy, fall_cause
from leap.go2.fullbody.observation import (
    OBSERVED_MIN_COUNT,
    fill_scan,
    loco_proprio,
    observed_heights,
    scan_heights,
)
from leap.go2.fullbody.protocol import FullBodyEvalConfig, evaluate_fullbody, run_layout
from leap.go2.fullbody.report import markdown_table, robustness_table, summarize_fullbody, write_outputs

__all__ = [
    "OBSERVED_MIN_COUNT",
    "SPAWN_CLEARANCE",
    "SPAWN_FOOTPRINT",
    "SPAWN_LEVEL_TOLERANCE",
    "SPAWN_SEARCH_RADIUS",
    "FullBodyEvalConfig",
    "FullBodyNavEnv",
    "LocoPolicy",
    "base_from_body",
    "body_from_base",
    "evaluate_fullbody",
    "fall_cause",
    "fill_scan",
    "level_spawn",
    "loco_proprio",
    "main_eval_nav",
    "markdown_table",
    "observed_heights",
    "robustness_table",
    "run_layout",
    "scan_heights",
    "square_offsets",
    "standing_base_height",
    "summarize_fullbody",
    "write_outputs",
]
