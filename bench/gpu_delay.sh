#!/usr/bin/env bash
# Issue 15 on one GPU (for the lead): the CUDA parametrisations of the delay/noise tests, then the
# delay-vs-tau=0 throughput benchmark at 20 and 200 agents per system. (-k cuda: the GPU kit has
# no CPU compiler, so only the cuda:0 parametrisations run.)
# Writes $OUT/delay-cuda-tests.log and $OUT/delay-cuda0.json (OUT defaults to bench/results).
set -u
source "$(dirname "$0")/gpu_env.sh"  # the sweepengine namespace without a pip install; python3 -P below
OUT=${OUT:-bench/results}
mkdir -p "$OUT"
timeout 240 python3 -P -m pytest -q -rs -p no:cacheprovider -k cuda tests/test_delay.py tests/test_engine.py \
    > "$OUT/delay-cuda-tests.log" 2>&1
echo "tests rc=$?"; tail -4 "$OUT/delay-cuda-tests.log"
timeout 300 python3 -P bench/delay_bench.py --device cuda:0 --agents 20 200 --tau 0.5 2.0 \
    --out "$OUT/delay-cuda0.json" 2>&1 | grep -v "^Module "
