#!/usr/bin/env bash
# The HTTP floor beside the search: what one server answers on this machine when the work
# per request is nothing (`GET /healthz`), a narrow exact scan (`/similar?label=LABEL`, 1% of
# a seeded store: a ~44 us kernel at 100K) and the approximate index (`/similar`), wrk on the
# same cores (2 threads, 64 connections, 15 s each, random stored ids), twice in turn.
#
#   scripts/bench/http_floor.sh DATA LABEL BIN
#
# DATA: a store seeded by `tdsearch seed` (the 100K store of ann_http.py, with its saved graph
# and DATA/ann-vectors-i8.toml); LABEL: `class-7` (1% of a seeded store). With 64 requests
# in flight the mean latency is 64 / throughput (Little's law), so a p99 under 10 ms needs
# more than 6,400 req/s whatever the server does; this shows how far each kind of request is
# from it. Prints one line per run: path, req/s, p50 and p99 (ms), statuses.
set -euo pipefail
DATA=$1; LABEL=$2; BIN=$3
. "$(dirname "$0")/seeded_server.sh"
seeded_setup "$DATA"
seeded_serve "$BIN" "$DATA" "$DATA/http-floor.log"
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); avx512: $(grep -qm1 avx512f /proc/cpuinfo && echo yes || echo no); load: $(cut -d' ' -f1-3 /proc/loadavg)"
for _ in 1 2; do
  for what in /healthz "label=$LABEL" unfiltered; do
    case $what in
      /healthz) path=/healthz; extra="" ;;
      unfiltered) path=""; extra="" ;;
      *) path=""; extra="&$what" ;;
    esac
    TDS_PATH="$path" TDS_EXTRA="$extra" TDS_IDS="$DATA/ids.txt" wrk -t2 -c64 -d15s --latency \
      -s "$WRK_LUA" "http://127.0.0.1:$PORT" | wrk_summary "$what"
  done
done
kill "$PID"; wait "$PID" || true
