#!/usr/bin/env bash
# One call on one H100: the CUDA tests of the kernel and harness, then the benchmark.
# Writes $OUT/cuda-tests.log, $OUT/bench-h100.json, $OUT/bench-h100.png, $OUT/gpu.txt.
# Budget: tests <= 150 s (Warp CUDA compiles), benchmark --budget ${BUDGET:-230} s for new
# configurations, then the fast-math accuracy check and the plot (the H100 runs took ~2 min).
set -u
source "$(dirname "$0")/gpu_env.sh"  # the sweepengine namespace without a pip install; python3 -P below
OUT=${OUT:-bench/results}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import torch; print('torch', torch.__version__)" >> "$OUT/gpu.txt" 2>&1
timeout 150 python3 -P -m pytest -q -rs -p no:cacheprovider tests/test_bench.py tests/test_engine.py tests/test_cross_device.py \
    > "$OUT/cuda-tests.log" 2>&1
echo "tests rc=$?"; tail -4 "$OUT/cuda-tests.log"
# the target sizes (100 and 10 per swarm) first, so a short budget still measures them
timeout 400 python3 -P -m sweepengine.bench --device cuda:0 --budget "${BUDGET:-230}" --agents 100 10 20 50 200 --out "$OUT/bench-h100.json" 2>&1 \
    | grep -v "^Module " | tail -120
