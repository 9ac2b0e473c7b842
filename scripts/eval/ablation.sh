#!/usr/bin/env bash
# The steps from the paper's TD to td-ms (docs/EVALUATION.md, "How td-ms was found"), each a
# descriptor id run by `tdsearch eval` on ../shared/data/tosca5k, clean and clean + NR 0.008
# mixed, held-out classes as queries against the whole database. Replaces the Python study
# scripts (scripts/eval_study*.py, deleted; in git history before scripts/eval/ existed).
# Descriptors cached in $OUT/cache (shared with scripts/eval/tosca5k.sh). Table:
#   python3 scripts/eval/tables.py --ablation eval-out/ablation/metrics.json
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=${DATA:-../shared/data/tosca5k}
OUT=${OUT:-eval-out}
BIN=${BIN:-target/release/tdsearch}
HELD=centaur,dog,horse,victoria
IDS=(
  td                                  # the paper's TD at unit area, t = 0.01: vertex histogram, min-max
  td/t=0.1                            #   same, t = 0.1
  td/w=area                           #   area-weighted histogram
  td/r=p1                             #   percentile range 1..99
  td-ms/r=minmax                      # deficit log10 D_t, t = 0.1, area histogram, min-max
  td-ms/r=-2:1.2                      #   fixed range [-2, 1.2] (absolute scale kept)
  td-ms/t=0.05,0.1,0.2,0.4/r=-2:1.2   #   multi-scale, fixed range, 32 bins each
  td-ms/r=q0                          #   quantile function, no trim
  td-ms/w=vertex                      #   quantile function, vertex weights, trim 2%
  td-ms                               #   quantile function, trim 2% (the default)
  td-ms/r=q0.05                       #   trim 5%
  td-ms/t=0.05,0.2/r=q0.05            #   multi-scale quantiles, 64 each, trim 5%
  td-ms/dn=none                       #   td-ms without denoising
  shapedna                            # ShapeDNA 50, lambda A / i
)
ARGS=()
for i in "${IDS[@]}"; do ARGS+=(-d "$i"); done
"$BIN" eval --dataset "$DATA" "${ARGS[@]}" --heldout $HELD --cache "$OUT/cache" --out "$OUT/ablation"
"$BIN" eval --dataset "$DATA" "${ARGS[@]}" --noise 0.008 --mix --heldout $HELD --cache "$OUT/cache" --out "$OUT/ablation"
