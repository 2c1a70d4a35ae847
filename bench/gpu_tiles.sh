#!/usr/bin/env bash
# Lent-GPU calls (after `source .gpu/b/gpu-second.sh`) for pair_loop "tiles" (Newton's third law in
# warp tiles, kernels/tiles.py) beside the engine's default loop, on one card. Stages, in the order
# given (two calls fit the 600 s limit: "tests pairs", then "fig4"):
#   tests  the CUDA tests of the tiles (kernels against the float64 NumPy reference) and the integrator's;
#   pairs  the pair force alone at 20 and 200 agents per system (bench/newton_tiles.py);
#   integrator  the whole RK4 step at N = 10 and 100 per swarm, S = 16384, default loop and tiles
#          (sweepengine.bench, pairs/s counting all M(M-1) directed pairs in both);
#   fig4   bench/early_exit.py fig4: the dense Fig.-4 cell without early exit (the baseline), with
#          early exit in the default loop (ratio) and in tiles, then the lam_min(theta) search in each.
# Results under $OUT: gpu.txt, cuda-tests.log, newton-tiles.json, bench-tiles.json, early-exit-gpu.json.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
here=$(cd "$(dirname "$0")" && pwd)
for stage in "$@"; do
  case $stage in
    tests)
      PYTEST_K=${PYTEST_K:-cuda} TESTS_S=${TESTS_S:-240} SWEEPENGINE_SRC=/tmp/se-tests \
        TESTS=${TESTS:-"tests/test_tiles.py tests/test_newton_tiles.py tests/test_engine.py tests/test_early_exit.py"} \
        bash "$here/gpu_check.sh" tests 2>&1 | tail -8 ;;
    pairs)
      ( export SWEEPENGINE_SRC=/tmp/se-newton; source "$here/gpu_env.sh"
        timeout ${NEWTON_S:-200} python3 -P "$here/newton_tiles.py" --device cuda:0 --seconds ${SECONDS_EACH:-1} \
          --out "$OUT/newton-tiles.json" ) 2>&1 | grep -v "^Module" | tail -8 ;;
    integrator)
      ( export SWEEPENGINE_SRC=/tmp/se-integrator; source "$here/gpu_env.sh"
        timeout ${INTEGRATOR_S:-150} python3 -P -m sweepengine.bench --device cuda:0 --agents 10 100 --systems 16384 \
          --impls warp_fused_fastmath_ratio warp_fused_fastmath_tiles_ratio --no-tune --no-plot --seconds 1 \
          --out "$OUT/bench-tiles.json" ) 2>&1 | grep -v "^Module" | tail -6 ;;
    fig4)
      v="ratio tiles"
      if grep -qE "(FAILED|ERROR).*test_(tiles|newton_tiles)" "$OUT/cuda-tests.log" 2> /dev/null; then
        v="ratio"; echo "fig4: the tiles failed their CUDA tests; timing the default loop only"
      fi
      VARIANTS=${VARIANTS:-$v} DENSE_VARIANTS=${DENSE_VARIANTS:-$v} EARLY_S=${EARLY_S:-560} \
        bash "$here/gpu_ratio.sh" fig4 ;;
    *) echo "unknown stage $stage (tests, pairs, integrator, fig4)"; exit 2 ;;
  esac
  e "$stage"
done
cat "$OUT/gpu.txt" 2> /dev/null
