#!/usr/bin/env bash
# GPU evidence in few calls: the CUDA tests (each kernel against the NumPy reference), then the
# named benchmarks, in the order given. On a CUDA machine where the package cannot be
# pip-installed, bench/gpu_env.sh stages it (see there); every Python runs with -P.
#
#     bash bench/gpu_check.sh tests early_exit          # CUDA tests, Fig.-4 early exit off/on + search
#     bash bench/gpu_check.sh tests paper               # the figure campaigns (bench/gpu_paper.sh)
#     bash bench/gpu_check.sh segment                   # what segmenting the time loop costs
#
# Writes under $OUT (default bench/results): gpu.txt (the card), cuda-tests.log (LOG=name.log
# renames it; PYTEST_K="cuda" passes -k, e.g. to run only the CUDA parametrisations), and per stage
# its JSON or log. Stages: tests, early_exit (EARLY_ARGS="--no-dense": the search alone), paper,
# delay, segment. TESTS="..." overrides the test files. (A "newton" stage timed pair_loop
# "newton" against "all" on 2026-12-15, bench/results/bench-gpu-newton-h100.json; that loop was
# then removed, bench/README.md.)
set -u
here=$(cd "$(dirname "$0")" && pwd)
source "$here/gpu_env.sh"
OUT=${OUT:-bench/results}
LOG=${LOG:-cuda-tests.log}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
stamp() { echo "== $1 $(date -u +%FT%TZ)"; }
for stage in "$@"; do
  stamp "$stage"
  case $stage in
    tests)
      # in this order (the integrator against its reference first; ls would sort them)
      files=${TESTS:-$(for f in tests/test_engine.py tests/test_buffers.py tests/test_cross_device.py tests/test_early_exit.py tests/test_pair_loop.py tests/test_relax.py tests/test_delay*.py; do [ -e "$f" ] && echo "$f"; done)}
      # one pytest per file, verbose with short tracebacks: a cap that ends one file still leaves
      # every earlier file's names and failures in the log
      : > "$OUT/$LOG"; t_end=$(( $(date +%s) + ${TESTS_S:-300} ))
      for f in $files; do
        left=$(( t_end - $(date +%s) )); [ "$left" -gt 5 ] || { echo "SKIPPED $f: over TESTS_S" >> "$OUT/$LOG"; continue; }
        echo "== $f $(date -u +%T)" >> "$OUT/$LOG"
        timeout "$left" python3 -P -m pytest -v --tb=short -rs -p no:cacheprovider ${PYTEST_K:+-k "$PYTEST_K"} "$f" 2>&1 \
          | grep -v "^Module" >> "$OUT/$LOG"
        echo "$f rc=${PIPESTATUS[0]}"
      done
      grep -E "PASSED|FAILED|ERROR|SKIPPED" "$OUT/$LOG" | grep -c PASSED | sed 's/^/passed: /'
      grep -E "FAILED|ERROR" "$OUT/$LOG" | head -10 ;;
    early_exit)
      timeout "${EARLY_S:-400}" python3 -P bench/early_exit.py fig4 --device cuda:0 --fast-math ${EARLY_ARGS:-} \
        --out "$OUT/early-exit-gpu.json" 2>&1 | grep -v "^Module" | tail -25 ;;
    paper)
      OUT="$OUT" timeout "${PAPER_S:-540}" bash "$here/gpu_paper.sh" 2>&1 | tail -25 ;;
    delay)
      # delay/noise throughput: --agents per swarm, i.e. 20 and 200 agents per system
      timeout "${DELAY_S:-200}" python3 -P -m sweepengine.bench --device cuda:0 --agents 10 100 --delay 0.5 2.0 \
        --no-plot --out "$OUT/delay-gpu.json" 2>&1 | grep -v "^Module" | tail -20 ;;
    segment)
      timeout "${SEGMENT_S:-75}" python3 -P bench/segment_cost.py --device cuda:0 > "$OUT/segment-cost-gpu.jsonl" 2>&1
      tail -3 "$OUT/segment-cost-gpu.jsonl" | cut -c1-300 ;;
    *) echo "unknown stage $stage (tests, early_exit, paper, delay, segment)"; exit 2 ;;
  esac
done
stamp done
