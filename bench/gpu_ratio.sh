#!/usr/bin/env bash
# Lent-GPU calls (after `source .gpu/b/gpu-second.sh`) for the fast build's exponent-ratio pair
# force (kernels/options.py: one exp2 per pair at l = 0.75 instead of two) beside the engine
# before it, on one card. (Run of 2026-12-15 20:22 UTC on an H200 also timed compaction of the live
# systems between launches, since removed: bench/README.md.) Stages, in the order given (two calls fit the 600 s limit: "tests pairs", then "fig4"):
#   tests  the CUDA tests of the ratio form, early exit and the integrator (NumPy reference);
#   pairs  pair throughput of both pair forces at N = 10 and 100 per swarm (sweepengine.bench);
#   prev   the same on an earlier commit's code, the same-run baseline of a kernel change
#          (PREV=file.tgz from `git archive COMMIT | gzip`, PREV_COMMIT=COMMIT; bench-prev.json);
#   shapes the ratio kernel's throughput at other block packings (bench/block_shape.py);
#   fig4   bench/early_exit.py fig4: the dense Fig.-4 cell without early exit (the baseline), with
#          early exit in the variants prior / ratio (/ ratio_b224), and the lam_min(theta) search
#          in each (VARIANTS="...", DENSE_VARIANTS="..." to choose; FIG4_ARGS="--no-dense": the search
#          alone). SHAPES_ARGS="..." passes options to bench/block_shape.py (e.g. --registers 64 80).
# Results under $OUT: gpu.txt, cuda-tests.log, bench-ratio.json, bench-prev.json, block-shape-gpu.json,
# early-exit-gpu.json.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
here=$(cd "$(dirname "$0")" && pwd)
# both pair forces at N = 10 and 100 per swarm, S = 16384 (the pairs and prev stages, on whichever
# staged code is first on PYTHONPATH)
pair_throughput() {
  timeout ${PAIRS_S:-150} python3 -P -m sweepengine.bench --device cuda:0 --agents 10 100 --systems 16384 \
    --impls warp_fused_fastmath warp_fused_fastmath_ratio --no-tune --no-plot --compile-configs --seconds 1 --out "$1"
}
for stage in "$@"; do
  case $stage in
    tests)
      PYTEST_K=${PYTEST_K:-cuda} TESTS_S=${TESTS_S:-200} SWEEPENGINE_SRC=/tmp/se-tests \
        TESTS=${TESTS:-"tests/test_exponent_ratio.py tests/test_early_exit.py tests/test_engine.py"} \
        bash "$here/gpu_check.sh" tests 2>&1 | tail -8 ;;
    pairs)
      ( export SWEEPENGINE_SRC=/tmp/se-pairs; source "$here/gpu_env.sh"
        nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total,driver_version --format=csv > "$OUT/gpu.txt"
        pair_throughput "$OUT/bench-ratio.json" ) 2>&1 | grep -v "^Module" | tail -8 ;;
    prev)
      ( rm -rf /tmp/prev && mkdir -p /tmp/prev && tar -xzf "${PREV:?PREV=file.tgz}" -C /tmp/prev
        export SWEEPENGINE_SRC=/tmp/se-prev SWEEPENGINE_COMMIT=${PREV_COMMIT:-unknown}; source /tmp/prev/bench/gpu_env.sh
        pair_throughput "$OUT/bench-prev.json" ) 2>&1 | grep -v "^Module" | tail -8 ;;
    fig4)
      keys='dense_no_early_exit_seconds|dense_early_exit[a-z0-9_]*seconds|dense_speedup[a-z0-9_]*|dense_outcomes_agree[a-z0-9_]*|dense_exited_fraction[a-z0-9_]*|search_seconds[a-z0-9_]*|search_collisions[a-z0-9_]*|search_rounds[a-z0-9_]*'
      SWEEPENGINE_SRC=/tmp/se-ee EARLY_S=${EARLY_S:-540} EARLY_ARGS="--variants ${VARIANTS:-prior ratio} --dense-variants ${DENSE_VARIANTS:-prior ratio} ${FIG4_ARGS:-}" \
        bash "$here/gpu_check.sh" early_exit > "$OUT/early-exit.log" 2>&1
      [ -f "$OUT/early-exit-gpu.json" ] || tail -20 "$OUT/early-exit.log"
      grep -hE "\"($keys)\"" "$OUT/early-exit-gpu.json"
      grep -E '"search_round_log|"Round|^ *[0-9.]+,$' "$OUT/early-exit-gpu.json" | tr -d '\n ' | cut -c1-1500; echo ;;
    shapes)
      ( export SWEEPENGINE_SRC=/tmp/se-shapes; source "$here/gpu_env.sh"
        timeout ${SHAPES_S:-120} python3 -P bench/block_shape.py --device cuda:0 ${SHAPES_ARGS:-} --out "$OUT/block-shape-gpu.json" ) \
        2>&1 | grep -v "^Module" | tail -10 ;;
    *) echo "unknown stage $stage (tests, pairs, prev, shapes, fig4)"; exit 2 ;;
  esac
  e "$stage"
done
