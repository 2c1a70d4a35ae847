#!/usr/bin/env bash
# One lent-GPU call (after `source .gpu/b/gpu-second.sh`): the Fig.-4 lam_min search of issue 13
# again (bench/early_exit.py via gpu_check.sh; DENSE=1 adds the dense grid off/on), now that the
# search's theory seeds cost one quadrature per cell type instead of one per cell, then (RATIOS=1;
# they ran on the CPU, docs/reproduction.md) the two ratios of docs/reproduction.md rows 2 and 4
# by search (campaigns/paper_ratios_search.toml), and the capture-window probe
# bench/fig4_window.toml. Results under $OUT: early-exit-gpu.json, gpu.txt, ratios-search.txt,
# window.txt.
export OUT PYTHONUNBUFFERED=1
export SWEEPENGINE_COMMIT=${SWEEPENGINE_COMMIT:-unknown}
T0=$(date +%s); e() { echo "== $1 at $(( $(date +%s) - T0 )) s"; }
keys='dense_no_early_exit_seconds|dense_early_exit_seconds|dense_speedup|dense_exited_fraction|search_seconds|search_collisions|search_rounds'
# DENSE=1: the dense grid off/on as well (~140 s more: on in both pair forces since 2026-12-15,
# bench/early_exit.py --dense-variants), the baseline in the same run
SWEEPENGINE_SRC=/tmp/se-ee EARLY_S=${EARLY_S:-280} EARLY_ARGS=$([ "${DENSE:-0}" = 1 ] || echo --no-dense) \
  bash bench/gpu_check.sh early_exit > /dev/null 2>&1
grep -hE "\"($keys)" "$OUT/early-exit-gpu.json"; grep -A6 search_round_log "$OUT/early-exit-gpu.json" | tr -d '\n '; echo
e early_exit
[ "${RATIOS:-0}" = 1 ] && ( export SWEEPENGINE_SRC=/tmp/se-ratios; source bench/gpu_env.sh
  nvidia-smi --query-gpu=name --format=csv,noheader
  timeout ${RATIOS_S:-120} python3 -P -m sweepengine run campaigns/paper_ratios_search.toml --store /tmp/ratios.zarr --no-progress
  timeout 60 python3 -P -m sweepengine analyze /tmp/ratios.zarr ) > "$OUT/ratios-search.txt" 2>&1
[ "${RATIOS:-0}" = 1 ] && { tail -25 "$OUT/ratios-search.txt"; e ratios; }
[ "${WINDOW:-1}" = 1 ] || exit 0  # WINDOW=0: the early-exit benchmark alone
( export SWEEPENGINE_SRC=/tmp/se-window; source bench/gpu_env.sh
  timeout ${WINDOW_S:-90} python3 -P -m sweepengine run bench/fig4_window.toml --store /tmp/window.zarr --no-progress \
    && timeout 60 python3 -P bench/mill_fraction_table.py /tmp/window.zarr ) > "$OUT/window.txt" 2>&1
tail -22 "$OUT/window.txt"; e window
