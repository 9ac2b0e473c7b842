# Sourced by the wrk benchmarks over a store seeded by `tdsearch seed` (label_filter.sh,
# http_floor.sh): `seeded_setup DATA` sets CFG (DATA/ann-vectors-i8.toml, else
# DATA/ann-approx.toml), PORT (a free one), ID (a stored shape) and WRK_LUA;
# `seeded_serve BIN DATA LOG` starts `tdsearch serve` on DATA and returns once /readyz
# answers and the graph answers `/similar` (PID is the server's; stop it by that pid: a copy
# of the binary under another name escapes `pkill -f "tdsearch serve"`); `wrk_summary LABEL`
# turns wrk's `WRK_JSON` line on stdin into one line: LABEL, req/s, p50 and p99 (ms),
# statuses.
seeded_setup() {
  local data=$1
  CFG="$data/ann-vectors-i8.toml"
  [ -f "$CFG" ] || CFG="$data/ann-approx.toml"
  PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  ID=$(head -1 "$data/ids.txt")
  WRK_LUA="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/reliability/wrk/similar.lua"
}

seeded_serve() {
  local bin=$1 data=$2 log=$3
  RUST_LOG=warn "$bin" serve --listen "127.0.0.1:$PORT" --data "$data" --config "$CFG" \
    > "$log" 2>&1 &
  PID=$!
  trap 'kill "$PID" 2>/dev/null || true' EXIT
  for _ in $(seq 1 600); do curl -sf "localhost:$PORT/readyz" >/dev/null && break; sleep 1; done
  kill -0 "$PID" 2>/dev/null || { echo "$bin did not start:"; cat "$log"; exit 1; }
  for _ in $(seq 1 600); do
    curl -s "localhost:$PORT/v1/shapes/$ID/similar?k=10" | grep -q approximate && break; sleep 1
  done
}

wrk_summary() {
  WHAT="$1" python3 -c '
import json, os, sys
line = next(l for l in sys.stdin if l.startswith("WRK_JSON "))
d = json.loads(line[len("WRK_JSON "):])
rps = d["requests"] / (d["duration_us"] / 1e6)
print("%s: %.0f req/s, p50 %.1f ms, p99 %.1f ms, %s"
      % (os.environ["WHAT"], rps, d["p50_ms"], d["p99_ms"], d["statuses"]))
'
}
