#!/usr/bin/env bash
# The evaluation of docs/EVALUATION.md: every descriptor on ../shared/data/tosca5k, clean and
# the paper's three noisy tests, with the held-out classes as queries against the whole
# database. Reads ../shared/data (academic-use TOSCA meshes, not in this repository); writes
# eval-out/ (metrics.json, summary.md, the SVG plots). Descriptors are cached in
# eval-out/cache, so a rerun only computes what changed. Tables: scripts/eval/tables.py.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=${DATA:-../shared/data/tosca5k}
OUT=${OUT:-eval-out}
BIN=${BIN:-target/release/tdsearch}
if [ ! -f "$DATA/labels.csv" ]; then
  echo "no dataset at $DATA (the TOSCA meshes live in ../shared/data, outside the repository)" >&2
  exit 1
fi
HELD=centaur,dog,horse,victoria
ALL=(-d td-ms -d td -d td-paper -d shapedna -d d2 -d evd)
"$BIN" eval --dataset "$DATA" "${ALL[@]}" --heldout $HELD --out "$OUT"
"$BIN" eval --dataset "$DATA" "${ALL[@]}" --noise 0.001 --mix --heldout $HELD --out "$OUT"
"$BIN" eval --dataset "$DATA" "${ALL[@]}" --noise 0.008 --mix --heldout $HELD --out "$OUT"
"$BIN" eval --dataset "$DATA" "${ALL[@]}" --noise 0.001 --noise 0.008 --mix --heldout $HELD --out "$OUT"
