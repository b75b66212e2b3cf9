#!/usr/bin/env bash
# The training-recipe ablation of docs/training.md ("The recipe ablation"): Active from scratch, one
# seed, equal budgets, the same tiles, several arms at once on one CUDA card, in stages of at most
# 10 minutes each.
#
#   tools/recipe_ablation.sh tiles            solve the arms' tile pool and the validation tiles once
#   tools/recipe_ablation.sh train [OUT]      one slice (SLICE_S, default 480 s) of every arm at once;
#                                             each arm resumes runs/ablation/ARM/checkpoint.pt if it
#                                             exists (else $CARRY_DIR/ARM.checkpoint.pt when set);
#                                             then packs the logs into OUT/ablation_logs.tgz and copies
#                                             the checkpoints of KEEP (default: every arm) to
#                                             OUT/ARM.checkpoint.pt
#   tools/recipe_ablation.sh export [OUT]     the policy file OUT/ARM.pt of every arm's checkpoint
#
# ARMS (default "today recipe nonorm fast") chooses the arms; their flags are in arm_flags below:
#   today   none of the recipe's changes: σ unbounded from 1, raw inputs, the raw action in the robot
#           state, schedules laid over the paper's 900 M steps, tiles drawn from the whole pool
#   sigma   today's recipe with the bound on the action noise alone (σ from 1, within [0.05, 1])
#   recipe  every change (the paper preset's defaults): σ from 1 within [0.05, 1], input normalisation,
#           the executed command in the robot state, schedules over --total-steps, each environment
#           kept in one terrain family (--env.tile-sampling family)
#   pool    recipe with every episode's tile drawn from the whole pool (the recipe before
#           2026-12-20; the arm called `recipe` in the measurements of 2026-12-19 and 2026-12-20)
#   family  the same flags as recipe, spelled out (the arm of that name in the 2026-12-20 fork)
#   sigma05 recipe with σ starting at 0.5
#   nonorm  recipe without the input normalisation
#   fast    the fast preset's options on the recipe: γ 0.995, the 15 s stall truncation, the
#           KL-adaptive learning rate
#   gamma   recipe with γ 0.995 alone (a fall's −2.5 is immediate, the success bonus seconds away)
# An arm named ARM-VARIANT (VARIANT: passive, sweep or gt) trains that variant with ARM's flags
# (e.g. recipe-passive); a bare ARM trains active.
# sigma05, nonorm and fast were measured on the pool recipe (before the presets kept each environment
# in one family): add --env.tile-sampling pool to their flags to repeat those runs.
# Common sizes: NUM_ENVS (2048) environments per arm with 32 minibatches (4096 samples each, like the
# paper's 64 · 4096 / 64), TOTAL_STEPS (40 M) budget, TILE_SEEDS (0-39: 200 tiles), validation every
# VALIDATE_EVERY (10) iterations at d = 0.3 / 0.6 / 1.0 with VAL_EPISODES (64) episodes per d and mode.
# CHECKPOINT_EVERY (10) iterations each arm writes its compact checkpoint (≈ 9 MB), so a slice
# killed at a job's time limit loses at most that many iterations.
# EXTRA_FLAGS go to every arm's leap-train (e.g. --no-validation-sampled: validate the mean action only).
# Run from the repository root with leap importable and Warp installed.
set -uo pipefail
stage=${1:?stage: tiles | train | export}
out=${2:-out/ablation}
mkdir -p "$out" runs/ablation
export PYTHONUNBUFFERED=1
export LEAP_SOLVE_WORKERS=${LEAP_SOLVE_WORKERS:-auto}
ARMS=${ARMS:-today recipe nonorm fast}
KEEP=${KEEP:-$ARMS}
NUM_ENVS=${NUM_ENVS:-2048}
MINIBATCHES=${MINIBATCHES:-32}
TOTAL_STEPS=${TOTAL_STEPS:-40000000}
TILE_SEEDS=${TILE_SEEDS:-$(seq -s ' ' 0 39)}
VALIDATE_EVERY=${VALIDATE_EVERY:-10}
VAL_EPISODES=${VAL_EPISODES:-64}
SLICE_S=${SLICE_S:-480}
CHECKPOINT_EVERY=${CHECKPOINT_EVERY:-10}
THREADS=${THREADS:-4}

arm_flags() {
  local today="--policy.init-log-std 0 --policy.log-std-bounds None --policy.no-normalize-obs --env.history-action raw --schedule-steps 900000000 --env.tile-sampling pool"
  case "$1" in
    today) echo "$today" ;;
    sigma) echo "--policy.no-normalize-obs --env.history-action raw --schedule-steps 900000000 --env.tile-sampling pool" ;;
    recipe) echo "" ;;
    pool) echo "--env.tile-sampling pool" ;;
    sigma05) echo "--policy.init-log-std -0.6931471805599453" ;;
    nonorm) echo "--policy.no-normalize-obs" ;;
    fast) echo "--gamma 0.995 --env.stall-timeout-s 15 --lr-schedule adaptive" ;;
    gamma) echo "--gamma 0.995" ;;
    family) echo "--env.tile-sampling family" ;;
    *) echo "unknown arm $1" >&2; return 1 ;;
  esac
}

common="--preset paper --backend warp --compile --num-envs $NUM_ENVS \
  --minibatches $MINIBATCHES --total-steps $TOTAL_STEPS --tile-seeds $TILE_SEEDS \
  --validate-every $VALIDATE_EVERY --validation-episodes $VAL_EPISODES --threads $THREADS --checkpoint-every $CHECKPOINT_EVERY --no-progress ${EXTRA_FLAGS:-}"

case "$stage" in
  tiles)
    python -c "
from leap.learn.config import paper
from leap.learn.train import build_tiles
from leap.learn.validation import validation_seeds
from leap.terrain.cache import load_or_solve_many
seeds = tuple(int(s) for s in '$TILE_SEEDS'.split())
cfg = paper('active', backend='warp', tile_seeds=seeds)
print(len(build_tiles(cfg, 'cuda')), 'training tiles cached')
req = [(f, s) for f in cfg.families for s in validation_seeds(cfg.validation_layouts)]
print(len(load_or_solve_many(req, resolution=cfg.tile_resolution, backend='warp', device='cuda')), 'validation tiles cached')
" 2>&1 | tail -3
    ;;
  train)
    pids=()
    for arm in $ARMS; do
      variant=active base=$arm
      case "$arm" in *-passive | *-sweep | *-gt) variant=${arm##*-} base=${arm%-*} ;; esac
      flags="--variant $variant $(arm_flags "$base")" || exit 2
      dir=runs/ablation/$arm
      mkdir -p "$dir"
      resume=()
      [ ! -f "$dir/checkpoint.pt" ] && [ -n "${CARRY_DIR:-}" ] && [ -f "$CARRY_DIR/$arm.checkpoint.pt" ] \
        && cp "$CARRY_DIR/$arm.checkpoint.pt" "$dir/checkpoint.pt"
      [ -f "$dir/checkpoint.pt" ] && resume=(--resume "$dir/checkpoint.pt")
      # shellcheck disable=SC2086
      python -m leap.learn.train $common $flags --log-dir "$dir" --time-budget-s "$SLICE_S" "${resume[@]}" \
        >> "$dir/stdout.log" 2>&1 &
      pids+=($!)
    done
    rc=0
    for p in "${pids[@]}"; do wait "$p" || rc=1; done
    for arm in $ARMS; do echo "== $arm"; tail -n 2 "runs/ablation/$arm/stdout.log"; done
    nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader
    tar czf "$out/ablation_logs.tgz" runs/ablation/*/validation.jsonl runs/ablation/*/stdout.log \
      runs/ablation/*/events.out.tfevents.* runs/ablation/*/metrics.jsonl 2>/dev/null
    for arm in $KEEP; do
      [ -f "runs/ablation/$arm/checkpoint.pt" ] && cp "runs/ablation/$arm/checkpoint.pt" "$out/$arm.checkpoint.pt"
    done
    ls -la "$out"
    exit $rc
    ;;
  export)
    for arm in $ARMS; do
      [ -f "runs/ablation/$arm/checkpoint.pt" ] || continue
      python -m leap.learn.checkpoint "runs/ablation/$arm/checkpoint.pt" "$out/$arm.pt" || exit 2
    done
    ls -la "$out"
    ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
