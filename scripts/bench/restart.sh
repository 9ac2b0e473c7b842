#!/usr/bin/env bash
# Issue 15: how long `tdsearch serve` takes to answer /readyz 200 on a seeded store, for each
# BIN in turn on the same data directory; every start is stopped with SIGTERM (a graceful
# stop, which writes the warm-start file in binaries that have one). The exact index only
# (`index.approximate_min_vectors = 0`), so no graph build runs beside the start.
#
#   scripts/bench/restart.sh DATA BIN [BIN ...]
#   scripts/bench/restart.sh /tmp/tds-ann-1000000 OLD NEW NEW OLD NEW NEW
#   HOG=1 scripts/bench/restart.sh ...     # with two busy loops on the cores (a loaded machine)
#
# DATA is a store seeded by `tdsearch seed` (scripts/bench/ann_http.py seeds one and writes
# DATA/ids.txt and DATA/ids.txt.descriptor-id). Prints one line per start: the time to
# /readyz, the RSS then, whether the start read the warm-start file (`tdsearch_warm_start`),
# how long the stop took, and the load average.
set -euo pipefail
data=${1:?usage: restart.sh DATA BIN [BIN ...]}
shift
[ $# -gt 0 ] || { echo "usage: restart.sh DATA BIN [BIN ...]" >&2; exit 2; }
port=${PORT:-18183}
cfg="$data/restart.toml"
printf '[index]\napproximate_min_vectors = 0\n[descriptor]\nspec = "%s"\n' \
  "$(cat "$data/ids.txt.descriptor-id")" > "$cfg"
hogs=()
if [ "${HOG:-0}" = 1 ]; then
  for _ in 1 2; do (while :; do :; done) & hogs+=($!); done
fi
trap 'for h in "${hogs[@]:-}"; do [ -n "$h" ] && kill "$h" 2>/dev/null; done' EXIT
id=$(sed -n 777p "$data/ids.txt")
echo "transparent huge pages: $(grep -o '\[[a-z+]*\]' /sys/kernel/mm/transparent_hugepage/enabled 2>/dev/null || echo unknown)"
for bin in "$@"; do
  log=$(mktemp)
  start=$(date +%s.%N)
  RUST_LOG=warn,tdsearch_engine=info "$bin" serve --listen "127.0.0.1:$port" --data "$data" \
    --config "$cfg" > "$log" 2>&1 &
  pid=$!
  until curl -s -o /dev/null -w '%{http_code}' "localhost:$port/readyz" 2>/dev/null | grep -q 200; do
    kill -0 "$pid" 2>/dev/null || { echo "$bin exited:"; cat "$log"; exit 1; }
    sleep 0.05
  done
  ready=$(echo "$(date +%s.%N) - $start" | bc)
  rss=$(awk '/VmRSS/ {printf "%.0f", $2 / 1024}' "/proc/$pid/status")
  curl -s -o /dev/null "localhost:$port/v1/shapes/$id/similar?k=10"
  warm=$(curl -s "localhost:$port/metrics" | awk '/^tdsearch_warm_start / {print $2}')
  stop=$(date +%s.%N)
  kill -TERM "$pid"
  wait "$pid" || true
  stopped=$(echo "$(date +%s.%N) - $stop" | bc)
  printf '%s: /readyz %.1f s, RSS %s MB, warm start %s, stop %.1f s, load %s\n' \
    "$bin" "$ready" "$rss" "${warm:-n/a}" "$stopped" "$(cut -d' ' -f1 /proc/loadavg)"
  rm -f "$log"
done
