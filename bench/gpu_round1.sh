#!/usr/bin/env bash
# One lent-GPU call's worth of evidence (issues 11, 15, 12), after `source .gpu/b/gpu-second.sh`:
# segment cost, delay/noise throughput, then the CUDA tests beside the delay/noise and headline
# paper campaigns (their wall times therefore share the card with the tests). Results under $OUT.
export OUT PYTHONUNBUFFERED=1 ANALYSIS_TGZ=0
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
SWEEPENGINE_SRC=/tmp/se-seg bash bench/gpu_check.sh segment 2>&1 | tail -4; e segment
SWEEPENGINE_SRC=/tmp/se-dl DELAY_S=75 bash bench/gpu_check.sh delay 2>&1 | tail -8; e delay
( export SWEEPENGINE_SRC=/tmp/se-paper
  OUT=$OUT/dd WORK=/tmp/gpu_delay FIRE=0 BUDGET=70 LIST="delay_lam_min noise_escape" timeout 200 bash bench/gpu_paper.sh > /dev/null 2>&1
  CROSS=0 BUDGET=100 LIST="fig_outcome" timeout 150 bash bench/gpu_paper.sh > /dev/null 2>&1 ) &
SWEEPENGINE_SRC=/tmp/se-tests TESTS_S=${TESTS_S:-200} TESTS=${TESTS:-"tests/test_delay.py tests/test_engine.py tests/test_cross_device.py tests/test_early_exit.py tests/test_pair_loop.py tests/test_relax.py tests/test_buffers.py tests/test_delay_analysis.py"} bash bench/gpu_check.sh tests 2>&1 | tail -20; e tests
wait; e all
grep "^==" "$OUT/dd/summaries.txt"; grep "^==" "$OUT/summaries.txt" | tail -15
