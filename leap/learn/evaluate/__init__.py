"""``leap-eval``: the paper's evaluation protocols on held-out layouts (SPEC §12; docs/evaluation.md).

* **Main** (paper Table I): per run (one checkpoint = one training seed, or one seed of the scripted
  planner baseline), ``episodes`` randomized episodes on each of ``layouts`` held-out layouts per
  family at d = 1. Reported: success % per family and their mean, mean ± std over the seeds of a
  row; fall, timeout and out-of-tile rates; median time to goal (successful episodes only).
* **Robustness** (Fig. 5): success, fall and timeout rates against the spawn distance d.
* **Gaze** (Fig. 6): dwell-time histogram of the camera direction (pan, tilt) over all main-protocol
  episodes, one traced episode on a shared tile.
* **Rollouts** (Fig. 4): trajectories on one held-out tile per family and an image strip of one
  episode (depth, both belief maps, the gaze).

Held-out layouts are the tile seeds ``HELDOUT_SEED_OFFSET + k`` (k = 0..layouts−1), disjoint from
``TRAIN_SEEDS`` (§2); a checkpoint whose training tiles overlap them is refused.

Every episode is seeded: a run's environment seed is derived from (eval seed, run seed, chunk), so
two invocations with the same arguments produce identical outcomes, tables and JSON.

Environment hooks: :class:`PinnedNavEnv` pins one tile per environment row (NavEnv's
``tile_assignment``) and keeps the final pose of finished episodes (``info["final_xy"]``); the
curriculum is frozen (``curriculum_step = 0``) with each environment's d set before its reset; rows
of several spawn distances share batches (the robustness sweep runs its points at once).

Modules (one concern each; every name below is re-exported here, and ``leap-eval`` is :func:`main`):

* :mod:`.runs` — :class:`Run`, the controllers (a policy's mean or sampled actions, :func:`with_action`),
  :func:`planner_runs`, the loading of checkpoints and shipped policies;
* :mod:`.episodes` — :class:`PinnedNavEnv`, :class:`GazeHistogram`, :class:`EpisodeTrace`,
  :func:`run_batch` (one batch's episode loop, also run by ``leap.go2.fullbody``), :func:`run_episodes`;
* :mod:`.protocol` — held-out layouts, :class:`EvalConfig`, :class:`EvalResult`, :func:`evaluate`;
* :mod:`.report` — :func:`summarize`, :func:`summarize_robustness`, :func:`markdown_table`, the JSON
  document and the output files;
* :mod:`.merge` — :func:`merge_results`, :func:`write_merged`: one protocol run in shards (``--merge``);
* :mod:`.cli` — the argument parser and :func:`main`.
"""

# Names outside ``__all__`` are re-exported as ``X as X`` for the callers that import them from the
# package (leap.go2.fullbody, the tests).
from leap.learn.evaluate.cli import main
from leap.learn.evaluate.episodes import PAN_BINS as PAN_BINS
from leap.learn.evaluate.episodes import TILT_BINS as TILT_BINS
from leap.learn.evaluate.episodes import EpisodeTrace, GazeHistogram, PinnedNavEnv, run_batch, run_episodes
from leap.learn.evaluate.merge import PROTOCOL_FIELDS as PROTOCOL_FIELDS
from leap.learn.evaluate.merge import load_results, merge_results, write_merged
from leap.learn.evaluate.protocol import (
    EVAL_ACTIONS,
    ROBUSTNESS_DIFFICULTIES,
    EvalConfig,
    action_runs,
    check_heldout,
    evaluate,
    heldout_seeds,
    load_heldout_tiles,
)
from leap.learn.evaluate.protocol import EvalResult as EvalResult
from leap.learn.evaluate.report import json_safe as json_safe
from leap.learn.evaluate.report import markdown_table, summarize, summarize_robustness
from leap.learn.evaluate.report import mean_std as mean_std
from leap.learn.evaluate.report import results_json as results_json
from leap.learn.evaluate.report import row_label as row_label
from leap.learn.evaluate.report import row_order as row_order
from leap.learn.evaluate.report import write_outputs as write_outputs
from leap.learn.evaluate.report import write_text_atomic as write_text_atomic
from leap.learn.evaluate.runs import ACTIONS as ACTIONS
from leap.learn.evaluate.runs import PLANNER_CAMERA as PLANNER_CAMERA
from leap.learn.evaluate.runs import PLANNER_RESOLUTION as PLANNER_RESOLUTION
from leap.learn.evaluate.runs import SAMPLED_SUFFIX as SAMPLED_SUFFIX
from leap.learn.evaluate.runs import SHIPPED_PREFIX as SHIPPED_PREFIX
from leap.learn.evaluate.runs import SHIPPED_SETS as SHIPPED_SETS
from leap.learn.evaluate.runs import (
    Controller,
    PolicyController,
    Run,
    load_policy_run,
    planner_runs,
    with_action,
)
from leap.learn.evaluate.runs import resolve_checkpoint as resolve_checkpoint
from leap.learn.evaluate.runs import shipped_name as shipped_name
from leap.learn.evaluate.runs import shipped_policies as shipped_policies

__all__ = [
    "EVAL_ACTIONS",
    "ROBUSTNESS_DIFFICULTIES",
    "Controller",
    "EpisodeTrace",
    "EvalConfig",
    "GazeHistogram",
    "PinnedNavEnv",
    "PolicyController",
    "Run",
    "action_runs",
    "check_heldout",
    "evaluate",
    "heldout_seeds",
    "load_heldout_tiles",
    "load_policy_run",
    "load_results",
    "main",
    "markdown_table",
    "merge_results",
    "planner_runs",
    "run_batch",
    "run_episodes",
    "summarize",
    "summarize_robustness",
    "with_action",
    "write_merged",
]
