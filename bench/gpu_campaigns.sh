#!/usr/bin/env bash
# Campaign-level GPU runs (bench/README.md), one call on one GPU right after bench/gpu_h100.sh:
#   the runner's CUDA test, quickstart on cuda:0 (systems/s), the Fig.-4-sized timing campaign
#   with fast math, fast math again through the Dask path (one GPU worker), then accurate
#   (ACCURATE=0 skips it).
#   Writes $OUT/campaigns.log, $OUT/fig4-h100-fast.json, $OUT/fig4-h100.json,
#   $OUT/fig4-h100-dask1-fast.json; with FIGS=1 also $OUT/figs.tgz (analysis + figures of the
#   accurate store; needs matplotlib on the machine, see bench/README.md).
set -u
source "$(dirname "$0")/gpu_env.sh"  # the sweepengine namespace without a pip install; python3 -P below
OUT=${OUT:-bench/results}
L=$OUT/campaigns.log
mkdir -p "$OUT" /tmp/figs
nvidia-smi --query-gpu=name --format=csv,noheader > "$L"
step() { echo "== $* ($(date +%T))" >> "$L"; }
fig4() { timeout "$1" python3 -P bench/fig4_timing.py --device cuda:0 "${@:2}" 2>&1 | grep -v "^Module" | tail -15 >> "$L"; }
step runner cuda tests
timeout 40 python3 -P -m pytest -q -rs -p no:cacheprovider -m cuda tests/test_runner.py 2>&1 | tail -3 >> "$L"
step quickstart cold
python3 -P -m sweepengine run campaigns/quickstart.toml --store /tmp/q1.zarr --device cuda:0 --no-progress >> "$L" 2>&1
step quickstart warm
python3 -P -m sweepengine run campaigns/quickstart.toml --store /tmp/q2.zarr --device cuda:0 --no-progress >> "$L" 2>&1
python3 -P -m sweepengine status /tmp/q2.zarr >> "$L" 2>&1
step fig4 fast-math
fig4 100 --fast-math --out "$OUT/fig4-h100-fast.json"
step fig4 fast-math, Dask, one GPU worker
fig4 120 --gpus 1 --fast-math --out "$OUT/fig4-h100-dask1-fast.json"
if [ "${ACCURATE:-1}" = 1 ]; then
  step fig4 accurate
  fig4 260 --store /tmp/fig4.zarr --out "$OUT/fig4-h100.json"
fi
if [ "${FIGS:-0}" = 1 ]; then
  step fig4 analyze and plot
  timeout 70 python3 -P -m sweepengine analyze /tmp/fig4.zarr > /tmp/figs/fig4-analyze.txt 2>&1
  timeout 50 python3 -P -m sweepengine plot /tmp/fig4.zarr --out /tmp/figs/fig4 >> /tmp/figs/fig4-analyze.txt 2>&1
  cat /tmp/figs/fig4-analyze.txt >> "$L"
  tar -czf "$OUT/figs.tgz" -C /tmp figs
fi
step done
