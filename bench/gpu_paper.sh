#!/usr/bin/env bash
# Every paper-scale figure campaign (campaigns/fig_*.toml) on one GPU, with the issue-12 analysis
# (classifier, lam_min(theta) with bootstrap intervals, theory from the simulated flocks), the
# figures and the numbers of docs/reproduction.md (bench/paper_numbers.py). One call, ~8 min cap:
#
#   OUT=/path bash bench/gpu_paper.sh          # DEVICE=cuda:0 by default; BUDGET=470 s of wall time
#   CAMPAIGNS=campaigns/cpu DEVICE=cpu OUT=/tmp/x bash bench/gpu_paper.sh   # the CPU-sized dry run (~2 min)
#   LIST="delay_lam_min noise_escape" FIRE=0 OUT=/path bash bench/gpu_paper.sh   # issue 15's demos instead
#
# Expected on one H100 (fast math, ~8.5e11 directed pair evaluations/s end to end, bench/README.md):
# collision work 2.5e13 (collapse) + 1.5e13 (limit cycle) + 2.1e12 (outcome) + 6e11 (asymmetric)
# + 5e10 (polarization) pairs, about 50 s of GPU time, plus the first CUDA compile (~1 min, once;
# Warp's kernel cache serves the later processes), analysis and plots on the host CPU (~1-2 min):
# about 3-4 min in all. A step that would start after BUDGET seconds is skipped and says so.
#
# Writes (at most 8 files come back from the lead's device tool):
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
  nvidia-smi --query-gpu=name,clocks.max.sm,memory.total --format=csv,noheader 2>&1; } > "$S"
# the one sweepengine namespace from this checkout, without pip (bench/gpu_env.sh); hence python3 -P
source "$(dirname "$0")/gpu_env.sh"
# the FIRE relaxation on this device, accurate and fast-math builds (one row each per N; residuals
# re-checked in float64, cost vs a collision; ~40 s, inside the same 90 s cap and BUDGET)
# and the committed CPU trajectory against this device (tests/test_cross_device.py)
if [ "${FIRE:-1}" = 1 ]; then
  say "FIRE relaxation check"
  timeout 90 python3 -P bench/relax_cost.py --device "$DEV" --agents 100 200 400 --steps 200 --fast-math 2>&1 | grep -v "^Module" >> "$S"
  timeout 90 python3 -P -m pytest -q -rs -p no:cacheprovider tests/test_cross_device.py 2>&1 | tail -3 >> "$S"
fi
# headline first (Fig. 4: lam_min(theta <= 0.1) at N = 100), then the larger ones
pack() {
  tar -czf "$OUT/figures.tgz" -C "$W" figures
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
