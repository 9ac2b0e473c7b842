#!/usr/bin/env bash
# Issue 15: where a loaded server's CPU goes. Starts `tdsearch serve` on a seeded store (DATA,
# e.g. /tmp/tds-ann-1000000 from ann_http.py) with CONFIG, waits until the graph answers, runs
# wrk (1 thread, 64 connections, 16 s, random stored ids) and meanwhile prints `vmstat 2`
# (idle CPU, blocks read) and `perf stat` of the server (CPU used, context switches, faults).
#
#   scripts/bench/server_probe.sh DATA CONFIG [PORT]
set -euo pipefail
D=$1; CFG=$2; PORT=${3:-18556}
cd "$(dirname "$0")/../.."
BIN=${BIN:-target/ci/tdsearch}
"$BIN" serve --data "$D" --config "$CFG" --listen "127.0.0.1:$PORT" > /tmp/server_probe.log 2>&1 &
P=$!
trap 'kill $P 2>/dev/null; wait $P 2>/dev/null || true' EXIT
for _ in $(seq 1 400); do curl -sf "localhost:$PORT/readyz" >/dev/null && break; sleep 0.5; done
ID=$(head -1 "$D/ids.txt")
for _ in $(seq 1 2000); do
  curl -s "localhost:$PORT/v1/shapes/$ID/similar?k=10" | grep -q approximate && break; sleep 0.5
done
export TDS_IDS=$D/ids.txt TDS_K=10 TDS_EXTRA=""
wrk -t1 -c64 -d16s -s scripts/reliability/wrk/similar.lua "http://127.0.0.1:$PORT" > /tmp/server_probe.wrk &
W=$!
sleep 3
vmstat 2 6 | tail -6
perf stat -e task-clock,context-switches,cpu-migrations,page-faults -p "$P" -- sleep 8 2>&1 |
  grep -E "task-clock|context|migr|faults"
wait $W
grep -E "Requests/sec|Latency" /tmp/server_probe.wrk
