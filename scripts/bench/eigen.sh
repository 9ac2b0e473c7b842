#!/usr/bin/env bash
# Side-by-side eigensolver benchmark: our solver (the `eigen_json` example of
# tdsearch-spectral, built with the ci profile; BIN=target/ci/tdsearch runs `tdsearch eigen`
# instead) against the Python reference (`ref_td.py`, scipy ARPACK shift-invert + SuperLU)
# on the same meshes and k, each run under /usr/bin/time -v. Prints the CPU model, then one
# markdown table per vector level with the ratio per row and the level that ran.
#
#   scripts/bench/eigen.sh                 # TOSCA perf meshes + perf spheres, k = 50 100 200
#   KS="200" MESHES="michael11 victoria21" scripts/bench/eigen.sh
#   RUNS="michael11:200 cat1:64" ...       # (mesh, k) pairs instead of MESHES x KS
#   SPHERES="5k 25k 50k 100k 200k" ...     # which perf spheres (default: all five)
#   REPEAT=3 ...                           # best of 3 interleaved runs of each side
#   SIMD_LEVELS="avx2 avx512" ...          # TDSEARCH_SIMD per table (default: the best level)
#   BASE_BIN=/tmp/eigen_json.old ...       # an earlier build, interleaved in the same rounds
#                                          # (a before/after table from one machine state)
#   CARGO_TARGET_DIR=...                   # where the example is built and run from
#
# The issue #13 measurement:
#   REPEAT=3 SIMD_LEVELS="avx2 avx512" \
#     RUNS="michael11:200 victoria21:200 cat1:64 horse6:64" scripts/bench/eigen.sh
#
# Meshes: ../shared/data/perf/*.off, then ../shared/data/tosca5k/meshes/*.off (e.g. cat0)
# (academic-use TOSCA data, read in place, never copied;
# skipped with a note when absent) and the perf spheres of make_meshes.py, generated into
# bench-out/eigen/meshes (gitignored). Results: bench-out/eigen/results.jsonl + the table.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SHARED=${SHARED:-$ROOT/../shared}
OUT=${OUT:-$ROOT/bench-out/eigen}
if [ -z "${PY:-}" ]; then
    PY=$ROOT/.refvenv/bin/python
    [ -x "$PY" ] || PY=$ROOT/../refvenv/bin/python
fi
mkdir -p "$OUT"
if [ -z "${NO_BUILD:-}" ]; then
    (cd "$ROOT" && cargo build --profile ci -p tdsearch-spectral --example eigen_json)
fi
exec "$PY" "$ROOT/scripts/bench/eigen.py" --root "$ROOT" --shared "$SHARED" --out "$OUT" "$@"
