#!/usr/bin/env bash
# Runs every mesh fuzz target one after the other (never in parallel: 2 cores), each for
# SECONDS (default 120), seeded with the malformed corpus of crates/mesh/tests/corpus.
# Usage (from the repository root): fuzz/run_all.sh [SECONDS] [TARGET...]
# Summary lines go to fuzz/artifacts/summary.txt; crashers to fuzz/artifacts/<target>/.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-120}
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(read_ply read_off read_obj read_stl read_gltf read_geometry read_any)
mkdir -p fuzz/artifacts
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t"
  cp -n crates/mesh/tests/corpus/* "fuzz/corpus/$t/" 2>/dev/null || true
  rm -f "fuzz/corpus/$t/expected.txt" "fuzz/corpus/$t/make_corpus.py"
  log="fuzz/artifacts/$t.log"
  set +e
  cargo +nightly fuzz run -O "$t" -- -max_total_time="$secs" -timeout=5 -rss_limit_mb=2048 \
    -max_len=65536 -print_final_stats=1 >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -a 'stat::number_of_executed_units' "$log" | awk '{print $2}' | tail -1)
  rss=$(grep -a 'stat::peak_rss_mb' "$log" | awk '{print $2}' | tail -1)
  crashes=$(ls "fuzz/artifacts/$t" 2>/dev/null | wc -l)
  echo "$(date -u +%FT%TZ) $t secs=$secs exit=$rc execs=${execs:-?} peak_rss_mb=${rss:-?} artifacts=$crashes" \
    | tee -a fuzz/artifacts/summary.txt
done
