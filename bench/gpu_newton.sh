#!/usr/bin/env bash
# One lent-GPU call (after `source .gpu/b/gpu-second.sh`) for the warp-tile Newton's-third-law
# experiment (bench/newton_tiles.py): its CUDA tests against the float64 NumPy reference, then the
# pair throughput of the engine's loop and the two tile variants at 20 and 200 agents per system.
# Results under $OUT: gpu.txt (the card, from bench/gpu_check.sh), cuda-tests.log, newton-tiles.json.
here=$(cd "$(dirname "$0")" && pwd)
export OUT PYTHONUNBUFFERED=1
LOG=cuda-tests.log TESTS=tests/test_newton_tiles.py TESTS_S=${TESTS_S:-120} PYTEST_K=cuda SWEEPENGINE_SRC=/tmp/se-tests \
  bash "$here/gpu_check.sh" tests 2>&1 | tail -3
( export SWEEPENGINE_SRC=/tmp/se-newton; source "$here/gpu_env.sh"
  timeout ${NEWTON_S:-240} python3 -P "$here/newton_tiles.py" --device cuda:0 --seconds ${SECONDS_EACH:-1} \
    --out "$OUT/newton-tiles.json" 2>&1 | grep -v "^Module" | tail -12 )
cat "$OUT/gpu.txt"
