#!/usr/bin/env bash
# The example client (examples/client.py, Python standard library only) against the real
# `tdsearch serve`: its `demo` on a server with open writes, then on a server with
# server.api_keys (TDSEARCH__SERVER__API_KEYS) given the key, and `auth-check` there (an upload
# without a key answers 401, one with a wrong key 403). Each server gets a fresh data directory
# in a temp dir and port 0; its address is read from the `tdsearch listening on http://ADDR`
# line, then /readyz is awaited. Builds nothing: give it the built binary in TDSEARCH_BIN
# (default target/ci/tdsearch). Fails if any client run fails; prints the server log then.
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${TDSEARCH_BIN:-target/ci/tdsearch}
if [ ! -x "$BIN" ]; then
  echo "example client: no tdsearch binary at $BIN (set TDSEARCH_BIN)" >&2
  exit 1
fi

TMP=$(mktemp -d)
SERVER_PID=""
stop_server() {
  if [ -n "$SERVER_PID" ]; then
    kill "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
    SERVER_PID=""
  fi
}
trap 'stop_server; rm -rf "$TMP"' EXIT

# start_server NAME [VAR=VALUE...]: `tdsearch serve` on 127.0.0.1:0 with the data directory
# $TMP/NAME and the given environment; sets URL and LOG once /readyz answers 200.
start_server() {
  local name=$1
  shift
  LOG="$TMP/$name.log"
  env "$@" "$BIN" serve --listen 127.0.0.1:0 --data "$TMP/$name" >"$TMP/$name.out" 2>"$LOG" &
  SERVER_PID=$!
  URL=""
  for _ in $(seq 600); do # 60 s
    URL=$(sed -n 's|^tdsearch listening on \(http://[^[:space:]/]*\).*|\1|p' "$TMP/$name.out")
    [ -n "$URL" ] && break
    if ! kill -0 "$SERVER_PID" 2>/dev/null; then
      echo "example client: tdsearch exited before listening; its log:" >&2
      cat "$LOG" >&2
      exit 1
    fi
    sleep 0.1
  done
  if [ -z "$URL" ]; then
    echo "example client: tdsearch printed no listening address in 60 s" >&2
    exit 1
  fi
  python3 - "$URL/readyz" <<'EOF'
import sys, time, urllib.error, urllib.request
deadline = time.monotonic() + 60
while True:
    try:
        with urllib.request.urlopen(sys.argv[1], timeout=5) as r:
            if r.status == 200:
                break
    except (urllib.error.URLError, OSError):
        pass
    if time.monotonic() > deadline:
        sys.exit(f"example client: {sys.argv[1]} did not answer 200 in 60 s")
    time.sleep(0.1)
EOF
  echo "== tdsearch serve ($name) at $URL"
}

# client ARGS...: examples/client.py against $URL; on failure shows the server log and fails.
client() {
  echo "== python3 examples/client.py --server $URL $*"
  if ! python3 examples/client.py --server "$URL" "$@"; then
    echo "example client: examples/client.py $* failed; the end of the server log:" >&2
    tail -n 40 "$LOG" >&2
    exit 1
  fi
}

start_server open
client demo
stop_server

KEY="example-$(python3 -c 'import uuid; print(uuid.uuid4().hex)')"
start_server keyed TDSEARCH__SERVER__API_KEYS="[\"$KEY\"]"
client auth-check
client --api-key "$KEY" demo
stop_server
echo "example client: OK"
