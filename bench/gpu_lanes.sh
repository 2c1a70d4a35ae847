#!/usr/bin/env bash
# One lent-GPU call (after `source .gpu/b/gpu-second.sh`) for lanes per agent (kernels/launch.py
# ``lanes_per_agent``): the CUDA tests of the lanes and of the kernels they touch; the Fig.-4 cell's
# dense run without early exit (the baseline), with early exit as the campaign is, at two lanes
# (ratio_l2) and in batches of 4096 (the campaign's size before 2026-12-24); the lambda_min(theta)
# search as the engine runs it and with two lanes in every round (ratio_l2; the 05:49 run below timed
# this as ratio_auto, rounds at lanes_per_agent under the two-wave rule); then the pair throughput at
# N = 100 per swarm, one and two lanes, below one wave (S = 264) and far above it (S = 16384).
# Run 2026-12-24 05:49 UTC on an H200 (bench/README.md "Lanes per agent"). Results under $OUT: gpu.txt,
# cuda-tests.log, early-exit-gpu.json, block-shape-lanes-264.json, block-shape-lanes-16384.json.
# DENSE_VARIANTS / FIG4_ARGS / EARLY_S trim the dense part where device time is short.
here=$(cd "$(dirname "$0")" && pwd)
export OUT PYTHONUNBUFFERED=1
TESTS="tests/test_lanes.py tests/test_exponent_ratio.py tests/test_early_exit.py" TESTS_S=${TESTS_S:-100} \
  bash "$here/gpu_ratio.sh" tests
VARIANTS="ratio ratio_l2" DENSE_VARIANTS=${DENSE_VARIANTS:-"ratio ratio_l2"} \
  FIG4_ARGS=${FIG4_ARGS:-"--systems-per-batch 4096"} EARLY_S=${EARLY_S:-330} bash "$here/gpu_ratio.sh" fig4
( export SWEEPENGINE_SRC=/tmp/se-lanes; source "$here/gpu_env.sh"
  for S in 264 16384; do
    timeout ${SHAPES_S:-40} python3 -P "$here/block_shape.py" --device cuda:0 --agents 100 --lanes 2 --systems "$S" \
      --out "$OUT/block-shape-lanes-$S.json" 2>&1 | grep -v "^Module" | tail -3
  done )
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm --format=csv,noheader
