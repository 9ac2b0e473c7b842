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
. "$(dirname "$0")/seeded_server.sh"
seeded_setup "$DATA"
for BIN in "$@"; do
  seeded_serve "$BIN" "$DATA" "$DATA/label-filter.log"
  for extra in "&label=$LABEL" "&label=$LABEL" ""; do
    TDS_EXTRA="$extra" TDS_IDS="$DATA/ids.txt" wrk -t2 -c64 -d15s --latency \
      -s "$WRK_LUA" "http://127.0.0.1:$PORT" | wrk_summary "$BIN ${extra:-unfiltered}"
  done
  kill "$PID"; wait "$PID" || true
done
