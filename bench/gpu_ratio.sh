#!/usr/bin/env bash
# One lent-GPU call (after `source .gpu/b/gpu-second.sh`): the fast build's exponent-ratio pair
# force (kernels/options.py; one exp2 per pair at l = 0.75 instead of two) against the
# two-exponential form, all in one run on one card:
#   1. the CUDA tests of the ratio form and of the integrator against the NumPy reference;
#   2. pair throughput of both forms at N = 10 and 100 per swarm (sweepengine.bench);
#   3. bench/early_exit.py fig4 --arithmetic both: the dense Fig.-4 cell without early exit
#      (two-exponential: the baseline), with early exit in both forms, and the lam_min(theta)
#      search in both forms.
# Results under $OUT: gpu.txt, cuda-tests.log, bench-ratio.json, early-exit-gpu.json.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
here=$(cd "$(dirname "$0")" && pwd)
if [ "${RUN_TESTS:-1}" = 1 ]; then
  PYTEST_K=cuda TESTS_S=${TESTS_S:-150} TESTS="tests/test_exponent_ratio.py tests/test_engine.py" \
    SWEEPENGINE_SRC=/tmp/se-tests bash "$here/gpu_check.sh" tests 2>&1 | tail -8
  e tests
fi
( export SWEEPENGINE_SRC=/tmp/se-pairs; source "$here/gpu_env.sh"
  timeout ${PAIRS_S:-120} python3 -P -m sweepengine.bench --device cuda:0 --agents 10 100 --systems 16384 \
    --impls warp_fused_fastmath warp_fused_fastmath_ratio --no-tune --no-plot --compile-configs --seconds 1 \
    --out "$OUT/bench-ratio.json" ) 2>&1 | grep -v "^Module" | tail -8
e pairs
keys='dense_no_early_exit_seconds|dense_early_exit_seconds|dense_early_exit_ratio_seconds|dense_speedup|dense_ratio_speedup|dense_ratio_total_speedup|dense_ratio_outcomes_agree_fraction|dense_exited_fraction|search_seconds|search_seconds_ratio|search_collisions|search_collisions_ratio|search_rounds'
SWEEPENGINE_SRC=/tmp/se-ee EARLY_S=${EARLY_S:-360} EARLY_ARGS="--arithmetic ${ARITHMETIC:-both} ${EARLY_ARGS:-}" \
  bash "$here/gpu_check.sh" early_exit > /dev/null 2>&1
grep -hE "\"($keys)\"" "$OUT/early-exit-gpu.json"
grep -A6 '"search_round_log' "$OUT/early-exit-gpu.json" | tr -d '\n '; echo
e early_exit
