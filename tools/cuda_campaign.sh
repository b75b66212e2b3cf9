#!/usr/bin/env bash
# The CUDA-machine campaign in stages that each fit in 10 minutes of a GPU machine.
#
#   tools/cuda_campaign.sh STAGE [OUT_DIR]      (OUT_DIR default: out/cuda)
#
# Stages:
#   check    CUDA conformance + the backends' CUDA tests (pytest), then a 4096-env raycast profile
#   bench    leap-bench raycast (taichi, warp, both BVH baselines, mujoco_warp if installed),
#            tiles (100 whole solves, serial vs workers), belief, eikonal (64 tiles), env (warp,
#            taichi) and train (paper preset, 4096 envs, warp), JSON + Markdown into OUT_DIR
#   throughput  the CUDA-graph measurements side by side (docs/benchmarks.md "CUDA graphs"): the
#            graphed-vs-eager equality tests on the card, then `leap-bench env` (4096 envs, warp) and
#            `leap-bench train` (paper preset, --compile, 2 warm-up + 3 timed iterations, one traced
#            with torch.profiler) with --no-cuda-graphs and --cuda-graphs. OUT_DIR gets
#            cuda_graph_tests.txt, env-*.json, train-*.json, profile-*/*.profile.md and the graphed
#            run's Chrome trace (8 files, within a call's limit); ≈ 6–8 min on a fresh machine.
#   tiles    prefill the tile cache for the paper preset on the GPU (run once per fresh machine; the
#            per-tile CPU stages run in one process per core, docs/terrains.md)
#   train V  one slice (540 s) of `leap-train --preset paper --variant V --backend warp --compile
#            --exact-resume --compact-copy`. Resumes OUT_DIR/runs/V/checkpoint.pt (exact: episodes go on
#            across the calls of one machine lease) when it exists, else $CARRY (a compact checkpoint
#            brought from an earlier machine), else warm-starts from $INIT_FROM (a policy file) when
#            set. Exports OUT_DIR/V.pt (policy file). Bring back OUT_DIR/runs/V/checkpoint.compact.pt
#            (≈ 9 MB; the exact one is ≈ 0.6 GB) to carry to the next machine (docs/training.md).
#            V may be several variants in one word ("passive sweep active gt"): they train at once on
#            the card, each for the same slice; then $CARRY_DIR/V.compact.pt and $INIT_DIR/V.pt take
#            the places of $CARRY and $INIT_FROM. Each run's output goes to OUT_DIR/runs/V/stdout_<time>.log.
#            A paper-preset process takes 20–27 GB of GPU memory: on an 80 GB H100 run one at a time
#            (three at once ran out of memory); on a 143 GB H200 the four variants fit at once, and with
#            --compile made 37 k env-steps/s together (docs/benchmarks.md).
#   eval     the full held-out protocol (SPEC §12: 100 layouts × 4 episodes × 5 families at d = 1, and the
#            robustness sweep d = 0.1 … 1.0 over 10 layouts × 2 episodes) of $CHECKPOINTS (default: the
#            shipped paper set) with Warp on CUDA: the held-out tiles are solved first (≈ 2.5 min on a
#            fresh machine, like the training pool), then one leap-eval per checkpoint runs, all at once,
#            into OUT_DIR/eval/shards/NAME (main protocol in one batch of 2000 environments, the sweep in
#            another), and `leap-eval --merge` joins the finished shards into OUT_DIR/eval (table.md,
#            results.json, robustness.png, gaze.png). LAYOUTS, EPISODES, ROBUSTNESS, ROB_LAYOUTS,
#            ROB_EPISODES, BATCH, MAX_STEPS, DEVICE (cuda), BACKEND (warp) override the protocol's sizes
#            for a smoke run; EVAL_TIMEOUT_S bounds each shard (an unfinished one is left out of the merge);
#            RESUME=1 keeps the shards an earlier call finished in OUT_DIR and runs only the others.
#   go2      one slice (SLICE_S, default 540 s, setup included) of `leap-go2 train-loco --preset gpu`
#            (LocoEnv on MuJoCo Warp, PPO on CUDA), resuming OUT_DIR/go2/checkpoint.pt (5.6 MB; when it
#            is missing, $CARRY, a checkpoint brought from an earlier machine, is copied there first); writes
#            OUT_DIR/go2/policy.pt and train_log.jsonl. Setup and kernel compile take ≈ 175 s on a fresh
#            machine and ≈ 20 s once Warp's kernel cache is warm; then ≈ 170–180 k samples/s on an H100 or
#            H200 with the card to itself (223 M samples in three calls, docs/go2.md)
#
# TILE_SEEDS="0 1 2 …" restricts the tile pool of `tiles` and `train` (default: the paper's 100 seeds
# per family); TOTAL_STEPS sets `train`'s budget, over which lr and c_e run (default: the preset's 900 M,
# 400 M for gt; keep it the same in every slice of one run); SLICE_S sets the training slice length [s]
# (default 540); THREADS the torch CPU threads of each training process (default: torch's, 4 when
# several variants train at once).
#
# Run from the repository root with leap importable (pip install -e . or PYTHONPATH=$PWD).
set -uo pipefail
stage=${1:?stage: check | bench | throughput | tiles | train VARIANT | eval | go2}
out=${2:-out/cuda}
[ "$stage" = train ] && { variant=${2:?train needs a variant (or several in one word)}; out=${3:-out/cuda}; }
mkdir -p "$out"
export PYTHONUNBUFFERED=1
export LEAP_SOLVE_WORKERS=${LEAP_SOLVE_WORKERS:-auto}  # per-tile CPU stages on every core (docs/terrains.md)
case "$stage" in
  check)
    python -m pytest -q conformance tests/backends/taichi/test_taichi_cuda.py \
      tests/backends/warp/test_cuda.py tests/backends/warp/test_cuda_codegen.py 2>&1 | tail -30 | tee "$out/check.log"
    ;;
  bench)
    baselines="column heightfield"
    python -c "import mujoco_warp" 2>/dev/null && baselines="$baselines mjwarp"
    python -m leap.bench.cli raycast --device cuda --baselines $baselines \
      --json "$out/raycast.json" --markdown "$out/raycast.md"
    python -m leap.bench.cli tiles --device cuda --backends warp --tiles 100 \
      --json "$out/tiles.json" --markdown "$out/tiles.md"
    python -m leap.bench.cli belief --device cuda --json "$out/belief.json" --markdown "$out/belief.md"
    python -m leap.bench.cli eikonal --device cuda --tiles 64 --warmup 1 --repeats 3 \
      --json "$out/eikonal.json" --markdown "$out/eikonal.md"
    python -m leap.bench.cli env --device cuda --json "$out/env.json" --markdown "$out/env.md"
    python -m leap.bench.cli train --device cuda --backends warp --variants passive active --warmup 2 \
      --repeats 5 --json "$out/train.json" --markdown "$out/train.md"
    ;;
  throughput)
    python -m pytest -q -p no:cacheprovider tests/learn/env/test_step_graph.py tests/learn/test_ppo.py \
      tests/backends/warp/test_cuda.py -k "cuda or capture" > "$out/cuda_graph_tests.txt" 2>&1
    tail -n 3 "$out/cuda_graph_tests.txt"
    for g in no-cuda-graphs cuda-graphs; do
      python -m leap.bench.cli env --device cuda --backends warp --envs 4096 --"$g" --json "$out/env-$g.json"
      python -m leap.bench.cli train --device cuda --backends warp --compile --"$g" --warmup 2 --repeats 3 \
        --json "$out/train-$g.json" --profile "$out/profile-$g"
    done
    rm -f "$out"/profile-no-cuda-graphs/*.trace.json.gz  # the eager trace: its summary is kept
    find "$out" -name '*.trace.json.gz' -size +15M -delete  # over a call's per-file limit
    ;;
  tiles)
    python -c "
import os
from leap.learn.config import paper
from leap.learn.train import build_tiles
seeds = os.environ.get('TILE_SEEDS', '').split()
cfg = paper('active', backend='warp', **({'tile_seeds': tuple(map(int, seeds))} if seeds else {}))
print(len(build_tiles(cfg, 'cuda')), 'tiles cached')"
    ;;
  train)
    read -r -a variants <<< "$variant"
    [ ${#variants[@]} -eq 1 ] || export THREADS=${THREADS:-4}
    for v in "${variants[@]}"; do
      dir="$out/runs/$v"; ckpt="$dir/checkpoint.pt"
      carry=${CARRY:-}; init=${INIT_FROM:-}
      if [ ${#variants[@]} -gt 1 ]; then
        carry=${CARRY_DIR:+$CARRY_DIR/$v.compact.pt}; init=${INIT_DIR:+$INIT_DIR/$v.pt}
        [ -n "$carry" ] && [ ! -f "$carry" ] && carry=""
        [ -n "$init" ] && [ ! -f "$init" ] && init=""
      fi
      start=()
      if [ -f "$ckpt" ]; then start=(--resume "$ckpt")
      elif [ -n "$carry" ]; then start=(--resume "$carry")
      elif [ -n "$init" ]; then start=(--init-from "$init"); fi
      mkdir -p "$dir"
      ( python -m leap.learn.train --preset paper --variant "$v" --backend warp --device cuda \
          --compile --no-progress --exact-resume --compact-copy --time-budget-s "${SLICE_S:-540}" \
          ${THREADS:+--threads $THREADS} --log-dir "$dir" ${TILE_SEEDS:+--tile-seeds $TILE_SEEDS} \
          ${TOTAL_STEPS:+--total-steps $TOTAL_STEPS} \
          "${start[@]}" > "$dir/stdout_$(date +%s).log" 2>&1
        rc=$?; echo "train $v: exit $rc"; tail -n 1 "$dir"/stdout_*.log
        [ $rc -eq 0 ] && python -m leap.learn.checkpoint "$ckpt" "$out/$v.pt" ) &
    done
    wait
    ;;
  eval)
    # One leap-eval process per checkpoint, all at once on the card (each steps its whole main protocol
    # in one batch and its robustness sweep in another), then `leap-eval --merge` joins the shards.
    if [ -n "${CHECKPOINTS:-}" ]; then read -r -a ckpts <<< "$CHECKPOINTS"
    else ckpts=(shipped:paper/passive shipped:paper/sweep shipped:paper/active shipped:paper/gt); fi
    dev=${DEVICE:-cuda}; be=${BACKEND:-warp}; layouts=${LAYOUTS:-100}
    python -c "
import sys
from leap import constants as C
from leap.learn.evaluate import load_heldout_tiles, load_policy_run
res = sorted({load_policy_run(c).resolution for c in sys.argv[1:]})
for r in res:
    print(len(load_heldout_tiles(C.FAMILIES, $layouts, resolution=r, backend='$be', device='$dev')), 'held-out tiles at', r, 'm')
" "${ckpts[@]}"
    shards=()
    for c in "${ckpts[@]}"; do
      name=$(basename "${c%.pt}"); [ "$name" = checkpoint ] && name=$(basename "$(dirname "$c")")
      shard="$out/eval/shards/$name"; shards+=("$shard"); mkdir -p "$shard"
      [ -n "${RESUME:-}" ] && [ -f "$shard/results.json" ] && { echo "eval $name: kept"; continue; }
      rm -f "$shard/results.json"  # a stale shard must not be merged if this run does not finish
      ( timeout "${EVAL_TIMEOUT_S:-100000}" python -m leap.learn.evaluate --checkpoint "$c" --backend "$be" \
          --device "$dev" --batch-size "${BATCH:-2000}" --layouts "$layouts" --episodes "${EPISODES:-4}" \
          --robustness ${ROBUSTNESS:-0.1 0.2 0.3 0.4 0.5 0.6 0.7 0.8 0.9 1.0} --robustness-layouts "${ROB_LAYOUTS:-10}" \
          --robustness-episodes "${ROB_EPISODES:-2}" ${MAX_STEPS:+--max-steps $MAX_STEPS} --out "$shard" \
          > "$shard/stdout.log" 2>&1
        echo "eval $name: exit $? after $SECONDS s" ) &
    done
    wait
    done_shards=(); for s in "${shards[@]}"; do [ -f "$s/results.json" ] && done_shards+=("$s"); done
    [ ${#done_shards[@]} -gt 0 ] && python -m leap.learn.evaluate --merge "${done_shards[@]}" --out "$out/eval"
    ;;
  go2)
    mkdir -p "$out/go2"
    if [ ! -f "$out/go2/checkpoint.pt" ] && [ -n "${CARRY:-}" ]; then cp "$CARRY" "$out/go2/checkpoint.pt"; fi
    python -m leap.go2.cli train-loco --preset gpu --time-budget-s "${SLICE_S:-540}" --out "$out/go2"
    ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
