#!/usr/bin/env bash
# Everything the GPU evidence needs in ONE call (after ../shared/gpu's first call), for when
# device time is short: CUDA tests, the benchmark (baselines in the same run), quickstart on the
# GPU (systems/s), the Fig.-4-sized campaign with fast math, then accurate if time is left.
# Writes $OUT/{gpu.txt,cuda-tests.log,bench-h100.json,bench.log,campaigns.log,fig4-*.json}.
set -u
OUT=${OUT:-bench/results}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import torch; print('torch', torch.__version__)" >> "$OUT/gpu.txt" 2>&1
timeout 120 python3 -m pytest -q -rA -p no:cacheprovider tests/test_engine.py tests/test_cross_device.py \
    tests/test_bench.py > "$OUT/cuda-tests.log" 2>&1
echo "tests done at ${SECONDS}s"; tail -2 "$OUT/cuda-tests.log"
timeout 150 python3 -m sweepengine.bench --device cuda:0 --budget 70 --out "$OUT/bench-h100.json" \
    > "$OUT/bench.log" 2>&1
echo "bench done at ${SECONDS}s"
L=$OUT/campaigns.log
nvidia-smi --query-gpu=name --format=csv,noheader > "$L"
timeout 30 python3 -m sweepengine run campaigns/quickstart.toml --store /tmp/q.zarr --device cuda:0 --no-progress >> "$L" 2>&1
python3 -m sweepengine status /tmp/q.zarr >> "$L" 2>&1
echo "== fig4 fast-math at ${SECONDS}s" >> "$L"
timeout 90 python3 bench/fig4_timing.py --device cuda:0 --fast-math --out "$OUT/fig4-h100-fast.json" >> "$L" 2>&1
left=$((${TOTAL:-400} - SECONDS))
echo "== fig4 accurate at ${SECONDS}s (limit ${left}s)" >> "$L"
[ "$left" -gt 60 ] && timeout "$left" python3 bench/fig4_timing.py --device cuda:0 --out "$OUT/fig4-h100.json" >> "$L" 2>&1
echo "== end at ${SECONDS}s" >> "$L"
tail -5 "$L"
