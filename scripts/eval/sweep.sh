#!/usr/bin/env bash
# t-sensitivity sweeps (docs/EVALUATION.md): TD as in the paper (unit area, min-max vertex
# histogram) and td-ms, at 10 heat times each, on ../shared/data/tosca5k; plus the shapes we
# make ourselves (scripts/eval/make_variants.py writes them to eval-out/variants first).
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=${DATA:-../shared/data/tosca5k}
OUT=${OUT:-eval-out}
BIN=${BIN:-target/release/tdsearch}
HELD=centaur,dog,horse,victoria
TS=(0.001 0.002 0.005 0.01 0.02 0.05 0.1 0.2 0.5 1)
ARGS=()
for t in "${TS[@]}"; do ARGS+=(-d "td/t=$t" -d "td-ms/k=200/t=$t"); done
"$BIN" eval --dataset "$DATA" "${ARGS[@]}" --heldout $HELD --out "$OUT/sweep"
if [ -f "$OUT/variants/labels-class.csv" ]; then
  V=(-d td-ms -d td-ms/w=vertex -d td-ms/dn=0.005 -d td -d shapedna -d d2 -d evd)
  "$BIN" eval --dataset "$OUT/variants" --labels labels-class.csv "${V[@]}" --out "$OUT/variants-class-out"
else
  echo "no self-made shapes: run .refvenv/bin/python scripts/eval/make_variants.py first" >&2
fi
