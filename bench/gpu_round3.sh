#!/usr/bin/env bash
# The Fig.-4 targets of issue 13 on one card, in one call (after `source .gpu/b/gpu-second.sh`):
# bench/early_exit.py fig4 with the fast-math build, dense off/on and the lam_min search, once with
# the default pair loop and once with Newton's third law (pair_loop "newton"), one after the other
# on an otherwise idle card. Results under $OUT: early-exit-gpu.json, early-exit-gpu-newton.json.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
keys='dense_no_early_exit_seconds|dense_early_exit_seconds|dense_speedup|dense_exited_fraction|dense_outcomes_agree|search_seconds|search_collisions|search_rounds|pair_loop|compile'
for pl in ${LOOPS:-all newton}; do
  SWEEPENGINE_SRC=/tmp/se-ee PAIR_LOOP=$pl EARLY_S=${EARLY_S:-280} bash bench/gpu_check.sh early_exit > /dev/null 2>&1
  grep -hE "\"($keys)" "$OUT"/early-exit-gpu$([ "$pl" = all ] || echo "-$pl").json | head -20
  e "$pl"
done
