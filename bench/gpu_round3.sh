#!/usr/bin/env bash
# The Fig.-4 targets of issue 13 on one card, in one call (after `source .gpu/b/gpu-second.sh`):
# bench/early_exit.py fig4 with the fast-math build, dense off/on and the lam_min search, once with
# the default pair loop and once with Newton's third law (pair_loop "newton"), one after the other
# on an otherwise idle card. Results under $OUT: early-exit-gpu.json, early-exit-gpu-newton.json.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
SWEEPENGINE_SRC=/tmp/se-ee source bench/gpu_env.sh
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
keys='dense_no_early_exit_seconds|dense_early_exit_seconds|dense_speedup|dense_exited_fraction|dense_outcomes_agree|search_seconds|search_collisions|search_rounds|pair_loop|compile'
for pl in ${LOOPS:-all newton}; do
  name=early-exit-gpu$([ "$pl" = all ] || echo "-$pl").json
  timeout "${EARLY_S:-280}" python3 -P bench/early_exit.py fig4 --device cuda:0 --fast-math --pair-loop "$pl" \
    --out "$OUT/$name" 2>&1 | grep -E "$keys" | head -20
  e "$pl"
done
