#!/usr/bin/env bash
# The baseline table of docs/EVALUATION.md "Every shared set": every descriptor on every data
# set in ../shared/data (tosca5k clean and clean + NR 0.008 mixed, shrec10, psb_train), a
# shape whose descriptor fails counted as a miss. One output directory per set under
# $OUT/shared/ (metrics.json, summary.md with the failures; descriptors cached in $OUT/cache,
# shared with scripts/eval/tosca5k.sh); then the table:
#   python3 scripts/eval/tables.py --shared eval-out/shared
set -euo pipefail
cd "$(dirname "$0")/../.."
SHARED=${SHARED:-../shared/data}
OUT=${OUT:-eval-out}
BIN=${BIN:-target/release/tdsearch}
ALL=(-d hybrid -d td-ms -d td -d shapedna -d d2 -d evd -d td-paper)
for set in tosca5k shrec10 psb_train; do
  if [ ! -f "$SHARED/$set/labels.csv" ]; then
    echo "no dataset at $SHARED/$set (academic-use meshes, outside the repository)" >&2
    exit 1
  fi
done
"$BIN" eval --dataset "$SHARED/tosca5k" "${ALL[@]}" --cache "$OUT/cache" --out "$OUT/shared/tosca5k"
"$BIN" eval --dataset "$SHARED/tosca5k" "${ALL[@]}" --cache "$OUT/cache" --noise 0.008 --mix --out "$OUT/shared/tosca5k"
"$BIN" eval --dataset "$SHARED/shrec10" "${ALL[@]}" --cache "$OUT/cache" --out "$OUT/shared/shrec10"
"$BIN" eval --dataset "$SHARED/psb_train" "${ALL[@]}" --cache "$OUT/cache" --out "$OUT/shared/psb_train"
