#!/usr/bin/env bash
# Side-by-side eigensolver benchmark: the release `tdsearch eigen` against the Python
# reference (`ref_td.py`, scipy ARPACK shift-invert + SuperLU) on the same meshes and k,
# each run under /usr/bin/time -v, printed as one markdown table.
#
#   scripts/bench_eigen.sh                 # TOSCA perf meshes + perf spheres, k = 50 100 200
#   KS="200" MESHES="michael11 victoria21" scripts/bench_eigen.sh
#   SPHERES="5k 25k 50k 100k 200k" ...     # which perf spheres (default: all five)
#   REPEAT=3 ...                           # best of 3 interleaved runs of each side
#
# Meshes: ../shared/data/perf/*.off (academic-use TOSCA data, read in place, never copied;
# skipped with a note when absent) and the perf spheres of make_meshes.py, generated into
# bench-out/eigen/meshes (gitignored). Results: bench-out/eigen/results.jsonl + the table.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
SHARED=${SHARED:-$ROOT/../shared}
OUT=${OUT:-$ROOT/bench-out/eigen}
PY=${PY:-$ROOT/.refvenv/bin/python}
mkdir -p "$OUT"
if [ -z "${NO_BUILD:-}" ]; then
    (cd "$ROOT" && cargo build --release -p tdsearch)
fi
exec "$PY" "$ROOT/scripts/bench_eigen.py" --root "$ROOT" --shared "$SHARED" --out "$OUT" "$@"
