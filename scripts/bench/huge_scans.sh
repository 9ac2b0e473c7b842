#!/usr/bin/env bash
# Huge scans (issue #11): time, peak RSS and descriptor change when the spectrum of a mesh with
# more vertices than a budget is computed on a simplified copy. docs/HUGE_MESHES.md has the
# results. A benchmark, not a test: it prints tables and asserts nothing.
#
#   scripts/bench/huge_scans.sh [a|b|c|all]
#
# Reads the academic meshes in ../shared/data (never copies them into the repository) and writes
# every derived mesh, log and cache under $OUT (default /tmp/huge). Needs /usr/bin/time and a
# Python with numpy ($PY, default /work/refvenv/bin/python).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
DATA="${DATA:-$ROOT/../shared/data}"
OUT="${OUT:-/tmp/huge}"
PY="${PY:-/work/refvenv/bin/python}"
BIN="$ROOT/target/ci/tdsearch"
WHAT="${1:-all}"
mkdir -p "$OUT"
[ -d "$DATA/perf" ] || { echo "no $DATA/perf: the benchmark meshes are not there" >&2; exit 1; }
if [ -z "${SKIP_BUILD:-}" ]; then
    (cd "$ROOT" && cargo build --profile ci -p tdsearch)
fi

# A midpoint-subdivided copy of DATA/perf/NAME.off, PASSES times, as OUT/NAME_sPASSES.off.
subdiv() {
    local name=$1 passes=$2 out="$OUT/${1}_s$2.off"
    [ -f "$out" ] || "$PY" "$ROOT/scripts/bench/subdivide.py" "$DATA/perf/$name.off" "$out" --passes "$passes" >&2
    echo "$out"
}

# describe MESH BUDGET: one JSON line with wall seconds, peak RSS and the stage timings.
describe() {
    local mesh=$1 budget=$2 tag
    tag="$(basename "$mesh" .off)-b$budget"
    /usr/bin/time -v "$BIN" describe --json --max-vertices "$budget" "$mesh" \
        >"$OUT/$tag.json" 2>"$OUT/$tag.time"
    "$PY" - "$OUT/$tag.json" "$OUT/$tag.time" "$budget" <<'PY'
import json, re, sys
d = json.load(open(sys.argv[1])); t = open(sys.argv[2]).read()
wall = re.search(r"Elapsed \(wall clock\) time.*: (.*)", t).group(1).split(":")
wall = sum(float(x) * 60 ** i for i, x in enumerate(reversed(wall)))
rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1)) / 1e6
tm = d["timings"]
print(json.dumps({"mesh": d["mesh"].split("/")[-1], "budget": int(sys.argv[3]),
    "vertices": d["n_vertices"], "spectral_vertices": d["spectral_vertices"],
    "laplacian": d["laplacian"],
    "k": d["params"]["k"], "wall_s": round(wall, 2), "rss_gb": round(rss, 3),
    "load_s": round(tm["load_s"], 2), "simplify_s": round(tm.get("simplify_s", 0), 2),
    "denoise_s": round(tm.get("denoise_s", 0), 2), "laplacian_s": round(tm.get("laplacian_s", 0), 2),
    "eigen_s": round(tm["eigen_s"], 2),
    "td_s": round(tm.get("td_s", 0), 2)}))
PY
}

# (a) the 840k-vertex scan and cat1 subdivided twice: the default budget three times (read
# the best), full resolution once (FULL=0 skips it: minutes and GBs).
if [ "$WHAT" = a ] || [ "$WHAT" = all ]; then
    m=$(subdiv michael11 2); c=$(subdiv cat1 2)
    for mesh in "$m" "$c"; do
        for _ in 1 2 3; do describe "$mesh" 20000; done
        [ "${FULL:-1}" = 0 ] || describe "$mesh" 0
    done | tee "$OUT/a.jsonl"
fi

# (c) time and RSS against the vertex count, default budget: tosca5k (5k), centaur4 (15.8k)
# subdivided 0 to 3 times (to 1.0M), michael11 (52.6k) twice (840k); full resolution up to 252k.
if [ "$WHAT" = c ] || [ "$WHAT" = all ]; then
    five="$DATA/tosca5k/meshes/cat0.off"
    {
        describe "$five" 20000
        describe "$DATA/perf/centaur4.off" 20000
        describe "$DATA/perf/centaur4.off" 0
        for p in 1 2; do describe "$(subdiv centaur4 $p)" 20000; describe "$(subdiv centaur4 $p)" 0; done
        describe "$(subdiv centaur4 3)" 20000
    } | tee "$OUT/c.jsonl"
fi

# (b) descriptor change: the default descriptor (td-ms) of each perf mesh at full resolution and
# at budgets 5k/10k/20k (one eval run per mesh and budget, each with its own cache, so the
# cached vector is that mesh's), and retrieval on tosca5k at full resolution against 2.5k.
if [ "$WHAT" = b ] || [ "$WHAT" = all ]; then
    B="$OUT/b"; mkdir -p "$B"
    for name in centaur4 horse6 cat1 victoria21 michael11; do
        mkdir -p "$B/ds-$name"
        ln -sf "$DATA/perf/$name.off" "$B/ds-$name/a.off"
        ln -sf "$DATA/perf/$name.off" "$B/ds-$name/b.off"
        printf 'file,class\na.off,x\nb.off,y\n' >"$B/ds-$name/labels.csv"
        for budget in 0 20000 10000 5000; do
            "$BIN" eval --dataset "$B/ds-$name" -d td-ms --jobs 1 --max-spectral-vertices "$budget" \
                --out "$B/out-$name-$budget" --cache "$B/cache-$name-$budget" 2>/dev/null >/dev/null
        done
    done
    for budget in 0 2500; do
        "$BIN" eval --dataset "$DATA/tosca5k" -d td-ms --max-spectral-vertices "$budget" \
            --out "$B/tosca5k-$budget" --cache "$B/tosca5k-cache-$budget" >/dev/null 2>&1
    done
    "$PY" "$ROOT/scripts/bench/huge_scans_b.py" "$B" | tee "$OUT/b.md"
fi
