#!/usr/bin/env bash
# The exports behind docs/EVALUATION.md "The hybrid descriptor": td-ms at five heat times,
# ShapeDNA (n = 63) and D2 of every shape of the three shared sets, from one gated
# eigensolve per mesh (same denoising, Laplacian and k = 64), then the study itself:
#   BIN=target/ci/tdsearch scripts/eval/hybrid_study.sh     (needs python3 with numpy)
set -euo pipefail
cd "$(dirname "$0")/../.."
SHARED=${SHARED:-../shared/data}
OUT=${OUT:-eval-out/hybrid}
BIN=${BIN:-target/release/tdsearch}
PY=${PY:-python3}
TD() { echo "td-ms/v1/unit/t=$1/k=64/b=128/q=deficit/w=area/dn=0.05:0.005:12/r=q0.02/L=auto"; }
ARGS=()
for t in 0.02 0.05 0.1 0.2 0.4; do ARGS+=(-d "$(TD "$t")"); done
ARGS+=(-d "shapedna/v1/n=63/b=128/dn=0.05:0.005:12/L=auto" -d d2)
"$BIN" eval --dataset "$SHARED/psb_train" "${ARGS[@]}" --cache "$OUT/cache" --out "$OUT/psb"
"$BIN" eval --dataset "$SHARED/shrec10" "${ARGS[@]}" --cache "$OUT/cache" --out "$OUT/shrec10"
"$BIN" eval --dataset "$SHARED/tosca5k" "${ARGS[@]}" --noise 0.008 --mix --cache "$OUT/cache" --out "$OUT/tosca"
"$PY" scripts/eval/hybrid_study.py "$OUT"
