#!/usr/bin/env bash
# The second lent-GPU call's worth of evidence (issues 11, 12, 13, 15), after
# `source .gpu/b/gpu-second.sh`: the segment cost again (records written in place), the remaining
# paper campaigns beside the CUDA tests and the GPU noise campaign's escape table (their wall
# times therefore share the card). Results under $OUT (8 files at most). As run on 2026-12-15
# (commit 86a074a) it ended with the Newton experiment (`gpu_check.sh newton`), since removed
# with pair_loop "newton" (bench/README.md).
export OUT PYTHONUNBUFFERED=1 ANALYSIS_TGZ=0
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
[ "${SEGMENT:-1}" = 1 ] && { SWEEPENGINE_SRC=/tmp/se-seg bash bench/gpu_check.sh segment 2>&1 | tail -4; e segment; }
( export SWEEPENGINE_SRC=/tmp/se-paper
  CROSS=0 BUDGET=${PAPER_BUDGET:-200} LIST="fig_collapse fig_limitcycle fig_asymmetric fig_polarization" timeout ${PAPER_S:-300} bash bench/gpu_paper.sh > /dev/null 2>&1 ) &
( export SWEEPENGINE_SRC=/tmp/se-tests TESTS_S=150
  TESTS="tests/test_early_exit.py tests/test_delay.py tests/test_relax.py tests/test_buffers.py" bash bench/gpu_check.sh tests 2>&1 | tail -12; e tests
  LOG=cuda-tests-k.log PYTEST_K="cuda and not without_one and not no_cuda_driver" TESTS="tests/test_runner.py tests/test_search.py tests/test_bench.py" TESTS_S=80 bash bench/gpu_check.sh tests 2>&1 | tail -8; e tests-k
  source bench/gpu_env.sh  # the escape table of docs/delay-noise.md: noise_escape again (bit for bit on one device)
  timeout 60 python3 -P -m sweepengine run campaigns/noise_escape.toml --store /tmp/ne.zarr --no-progress > /dev/null 2>&1 \
    && timeout 60 python3 -P bench/escape_table.py /tmp/ne.zarr > "$OUT/escape-table.txt" 2>&1; e escape ) &
wait; e paper
grep "^==" "$OUT/summaries.txt"; head -30 "$OUT/escape-table.txt"
