#!/usr/bin/env bash
# Transparent huge pages and the graph path, side by side: two servers of one binary on two
# copies of one seeded store, one started with the kernel's THP mode as it is (`madvise`,
# the usual default: none of usearch's memory gets huge pages, it does not ask for them),
# the other with the mode set to `always` for its start (its memory faulted in as 2 MB pages
# where it can be; the mode is put back right after, so the first server's pages stay small:
# khugepaged only collapses advised regions in `madvise` mode). Then wrk (1 thread, 64
# connections, random stored ids) alternates between them ROUNDS times.
#
#   sudo scripts/bench/huge_pages.sh DATA BIN [ROUNDS] [SECONDS]
#   scripts/bench/huge_pages.sh /tmp/tds-ann-1000000 target/ci/tdsearch 3 20
#
# DATA: a store seeded by `tdsearch seed` with its saved graph (ann_http.py --keep-graph
# leaves one). Needs root (it writes /sys/kernel/mm/transparent_hugepage/enabled) and
# disk for one copy of DATA/db and DATA/graphs (removed at exit). Prints each server's RSS
# and AnonHugePages, then one line per run.
set -euo pipefail
DATA=$1; BIN=$2; ROUNDS=${3:-3}; SECS=${4:-20}
THP=/sys/kernel/mm/transparent_hugepage/enabled
[ -w "$THP" ] || { echo "needs root: $THP is not writable" >&2; exit 2; }
mode=$(grep -o '\[[a-z+]*\]' "$THP" | tr -d '[]')
[ "$mode" != always ] || { echo "THP is 'always' already: nothing to compare" >&2; exit 2; }
. "$(dirname "$0")/seeded_server.sh"
seeded_setup "$DATA"
COPY=$(mktemp -d)
# Both start the same way, reading the store (a copy cannot use the warm-start file).
rm -f "$DATA/warm-start"
cp -r "$DATA/db" "$DATA/graphs" "$COPY/"
pids=()
cleanup() {
  echo "$mode" > "$THP"
  for p in "${pids[@]:-}"; do [ -n "$p" ] && kill "$p" 2>/dev/null; done
  wait 2>/dev/null || true
  rm -rf "$COPY"
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
# serve DATA PORT: starts a server, returns once the graph answers.
serve() {
  RUST_LOG=warn "$BIN" serve --listen "127.0.0.1:$2" --data "$1" --config "$CFG" \
    > "$1/huge-pages.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 1 600); do
    curl -s "localhost:$2/v1/shapes/$ID/similar?k=10" | grep -q approximate && return; sleep 1
  done
  echo "$BIN did not answer from the graph:"; cat "$1/huge-pages.log"; exit 1
}
small=$(free_port); serve "$DATA" "$small"
echo always > "$THP"
huge=$(free_port); serve "$COPY" "$huge"
echo "$mode" > "$THP"
sleep 5
for i in 0 1; do
  awk -v who="$([ $i = 0 ] && echo "THP $mode" || echo "THP always")" \
    '/^Rss/ {r=$2} /^AnonHugePages/ {h=$2} END {printf "%s: RSS %.0f MB, AnonHugePages %.0f MB\n", who, r/1024, h/1024}' \
    "/proc/${pids[$i]}/smaps_rollup"
done
for r in $(seq 1 "$ROUNDS"); do
  for p in "$small" "$huge"; do
    what="round $r, THP $([ "$p" = "$small" ] && echo "$mode" || echo always)"
    TDS_IDS="$DATA/ids.txt" wrk -t1 -c64 -d"${SECS}s" --latency -s "$WRK_LUA" \
      "http://127.0.0.1:$p" | wrk_summary "$what"
  done
done
