#!/usr/bin/env bash
# A 1% label filter over HTTP, side by side for several binaries on one seeded store.
#
#   scripts/bench/label_filter.sh DATA LABEL BIN [BIN...]
#
# DATA: a store seeded by `tdsearch seed` (e.g. the 1M store of ann_http.py, with its saved
# graph and DATA/ann-vectors-i8.toml); LABEL: a label of the store (`class-7`: 1% of a
# seeded store). For each binary in turn: `tdsearch serve` on DATA, wait until /readyz and
# the graph answer, then wrk (2 threads, 64 connections, 15 s, random stored ids) twice with
# `&label=LABEL` and once unfiltered; the server is stopped (by its pid) before the next.
# Prints one line per run: binary, filter, req/s, p50 and p99 (ms), statuses.
set -euo pipefail
DATA=$1; LABEL=$2; shift 2
HERE="$(cd "$(dirname "$0")/.." && pwd)/reliability"
CFG="$DATA/ann-vectors-i8.toml"
[ -f "$CFG" ] || CFG="$DATA/ann-approx.toml"
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
id=$(head -1 "$DATA/ids.txt")
SUMMARY=$(cat <<'PY'
import json, os, sys
d = json.loads(sys.stdin.read()[len("WRK_JSON "):])
rps = d["requests"] / (d["duration_us"] / 1e6)
b, e = os.environ["BIN"], os.environ["EXTRA"]
print(f"{b} {e}: {rps:.0f} req/s, p50 {d['p50_ms']:.1f} ms, p99 {d['p99_ms']:.1f} ms, {d['statuses']}")
PY
)
for BIN in "$@"; do
  RUST_LOG=warn "$BIN" serve --listen "127.0.0.1:$PORT" --data "$DATA" --config "$CFG" \
    > "$DATA/label-filter.log" 2>&1 &
  PID=$!
  trap 'kill "$PID" 2>/dev/null || true' EXIT
  for _ in $(seq 1 600); do curl -sf "localhost:$PORT/readyz" >/dev/null && break; sleep 1; done
  kill -0 "$PID" 2>/dev/null || { echo "$BIN did not start:"; cat "$DATA/label-filter.log"; exit 1; }
  for _ in $(seq 1 600); do
    curl -s "localhost:$PORT/v1/shapes/$id/similar?k=10" | grep -q approximate && break; sleep 1
  done
  for extra in "&label=$LABEL" "&label=$LABEL" ""; do
    TDS_EXTRA="$extra" TDS_IDS="$DATA/ids.txt" wrk -t2 -c64 -d15s --latency \
      -s "$HERE/wrk/similar.lua" "http://127.0.0.1:$PORT" | grep WRK_JSON |
      BIN="$BIN" EXTRA="${extra:-unfiltered}" python3 -c "$SUMMARY"
  done
  kill "$PID"; wait "$PID" || true
done
