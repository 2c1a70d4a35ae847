#!/usr/bin/env bash
# Every paper-scale figure campaign (campaigns/fig_*.toml) on one GPU, with the analysis of
# `sweepengine analyze` (the classifier of docs/physics.md §8, lam_min(theta) with bootstrap
# intervals, theory from the simulated flocks), the figures and the numbers of
# docs/reproduction.md (bench/paper_numbers.py). One call, ~8 min cap:
#
#   OUT=/path bash bench/gpu_paper.sh          # DEVICE=cuda:0 by default; BUDGET=470 s of wall time
#   CAMPAIGNS=campaigns/cpu DEVICE=cpu OUT=/tmp/x WORK=/tmp/paper_cpu bash bench/gpu_paper.sh
#                                              # the CPU-sized campaigns on the CPU, about 2.5 min on
#                                              # 2 CPU cores (own WORK: same store names as the GPU run's)
#   LIST="delay_lam_min noise_escape" FIRE=0 OUT=/path bash bench/gpu_paper.sh   # the delay and noise campaigns (docs/delay-noise.md) instead
#
# Expected on one H100 (fast math, ~8.5e11 directed pair evaluations/s end to end, bench/README.md):
# work by `sweepengine run ... --dry-run`: fig_collapse 2.6e13 + fig_limitcycle 1.5e13 +
# fig_outcome 2.1e12 + fig_asymmetric 6.4e11 + fig_polarization 5.4e10 = 4.4e13 pairs (the same
# numbers as docs/figures/README.md), about 50 s of GPU time, plus the first CUDA compile (~1 min,
# once; Warp's kernel cache serves the later processes), analysis and plots on the host CPU
# (~1-2 min): about 3-4 min in all. A step that would start after BUDGET seconds is skipped and
# says so. Not yet run on a GPU.
#
# Writes three files, few and small so that they can be copied back from a remote GPU machine
# (stores stay under WORK, default /tmp/gpu_paper/<campaign>.zarr):
#   $OUT/summaries.txt  device, the FIRE residuals at N = 100/200/400 on this device (accurate and
#                       fast math), per-step timings,
#                       every `analyze` summary, the reproduction numbers
#   $OUT/figures.tgz    figures/<campaign>/*.png|pdf (both tarballs rewritten after every campaign)
#   $OUT/analysis.tgz   each store's analysis group and attributes (small; for re-plotting)
set -u
OUT=${OUT:-/tmp/gpu_paper_out}
DEV=${DEVICE:-cuda:0}
BUDGET=${BUDGET:-470}
W=${WORK:-/tmp/gpu_paper}
CAMPAIGNS=${CAMPAIGNS:-campaigns}
S=$OUT/summaries.txt
mkdir -p "$OUT" "$W/figures"
T0=$(date +%s)
since() { echo $(( $(date +%s) - T0 )); }
say() { echo "== $* (t = $(since) s)" >> "$S"; }
{ echo "bench/gpu_paper.sh $(date -u +%FT%TZ) device $DEV"; git rev-parse HEAD 2>/dev/null
  if command -v nvidia-smi > /dev/null; then nvidia-smi --query-gpu=name,clocks.max.sm,memory.total --format=csv,noheader 2>&1
  else echo "no nvidia-smi here (CPU run)"; fi; } > "$S"
# the one sweepengine namespace from this checkout, without pip (bench/gpu_env.sh); hence python3 -P
source "$(dirname "$0")/gpu_env.sh"
# the FIRE relaxation on this device, accurate and fast-math builds (one row each per N; residuals
# re-checked in float64, cost vs a collision; ~40 s, inside the same 90 s cap and BUDGET)
# and the committed CPU trajectory against this device (tests/test_cross_device.py; CROSS=0 leaves
# it out where the caller runs the CUDA tests beside this script)
if [ "${FIRE:-1}" = 1 ]; then
  say "FIRE relaxation check"
  timeout 90 python3 -P bench/relax_cost.py --device "$DEV" --agents 100 200 400 --steps 200 --fast-math 2>&1 | grep -v "^Module" >> "$S"
  if [ "${CROSS:-1}" != 1 ]; then echo "tests/test_cross_device.py left to the caller (CROSS=0)" >> "$S"
  elif python3 -c "import pytest" 2> /dev/null; then
    timeout 90 python3 -P -m pytest -q -rs -p no:cacheprovider tests/test_cross_device.py 2>&1 | tail -3 >> "$S"
  else echo "tests/test_cross_device.py not run: no pytest here (pip install -e '.[test]')" >> "$S"; fi
fi
# headline first (Fig. 4: lam_min(theta <= 0.1) at N = 100), then the larger ones
pack() {
  tar -czf "$OUT/figures.tgz" -C "$W" figures
  [ "${ANALYSIS_TGZ:-1}" = 1 ] || return 0  # ANALYSIS_TGZ=0: figures and summaries only (fewer files back)
  tar -czf "$OUT/analysis.tgz" -C "$W" $(cd "$W" && for s in *.zarr; do echo "$s/analysis $s/zarr.json"; done) 2>> "$S"
}
declare -A FIGS=(
  [fig_outcome]="outcome_map polarization snapshots trajectories gamma lam_min_curve"
  [fig_collapse]="collapse outcome_map polarization excursion lam_min_curve"
  [fig_limitcycle]="excursion trajectories outcome_map lam_min_curve"
  [fig_asymmetric]="outcome_map polarization collapse lam_min_curve"
  [fig_polarization]="polarization outcome_map trajectories lam_min_curve"
  [delay_lam_min]="tau_map lam_min_curve outcome_map"
  [noise_escape]="escape noise_map"
)
for c in ${LIST:-fig_outcome fig_collapse fig_limitcycle fig_asymmetric fig_polarization}; do
  if [ "$(since)" -gt "$BUDGET" ]; then say "$c SKIPPED: over the ${BUDGET} s budget"; continue; fi
  st=$W/$c.zarr
  say "$c run"
  python3 -P -m sweepengine run "$CAMPAIGNS/$c.toml" --store "$st" --device "$DEV" --dry-run >> "$S" 2>&1
  timeout 240 python3 -P -m sweepengine run "$CAMPAIGNS/$c.toml" --store "$st" --device "$DEV" --no-progress >> "$S" 2>&1 \
    || { say "$c run FAILED or timed out (rc $?)"; continue; }
  python3 -P -m sweepengine status "$st" >> "$S" 2>&1
  say "$c analyze"
  timeout 150 python3 -P -m sweepengine analyze "$st" >> "$S" 2>&1 || { say "$c analyze FAILED (rc $?)"; continue; }
  say "$c plot"
  figs=(); for f in ${FIGS[$c]}; do figs+=(--figure "$f"); done
  timeout 120 python3 -P -m sweepengine plot "$st" --out "$W/figures/$c" "${figs[@]}" >> "$S" 2>&1 \
    || say "$c plot rc $? (a figure was skipped, see its warning above, or plotting failed)"
  if [ "${FIRE:-1}" = 1 ]; then  # this store's reproduction numbers (each claim uses one campaign)
    say "$c reproduction numbers"
    timeout 60 python3 -P bench/paper_numbers.py "$st" >> "$S" 2>&1
  fi
  pack  # after every campaign: a call capped later still brings back what is done
done
say "done"
