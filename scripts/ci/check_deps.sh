#!/usr/bin/env bash
# The dependency arrow of ARCHITECTURE.md, checked on the resolved graph (Cargo.lock):
#   cli -> server -> engine -> nats -> queue/store/index -> descriptor -> spectral -> mesh
# No crate below `server` may depend (directly or not) on axum, hyper or tower-http; the
# numerical crates (mesh, spectral, descriptor, index) may not depend on sled, tokio or any
# HTTP/NATS client either, nor (directly) on serde/serde_json. Exits non-zero and names the offending path.
set -euo pipefail
cd "$(dirname "$0")/../.."
fail=0
check() {
  local crate=$1 pattern=$2 depth=${3:-}
  local hits
  local tree
  if ! tree=$(cargo tree --locked -q -p "$crate" -e normal --prefix none ${depth:+--depth $depth}); then
    echo "FAIL: cargo tree -p $crate failed"
    fail=1
    return
  fi
  hits=$(echo "$tree" | sed 's/ .*//' | sort -u | grep -E "^($pattern)$" || true)
  if [ -n "$hits" ]; then
    echo "FAIL: $crate depends on: $(echo "$hits" | tr '\n' ' ')"
    fail=1
  else
    echo "ok: $crate has none of ($pattern)"
  fi
}
http='axum|axum-core|hyper|hyper-util|tower-http|tower|utoipa'
for c in tdsearch-engine tdsearch-nats tdsearch-queue tdsearch-store tdsearch-index tdsearch-eval \
         tdsearch-descriptor tdsearch-spectral tdsearch-mesh; do
  check "$c" "$http"
done
for c in tdsearch-mesh tdsearch-spectral tdsearch-descriptor tdsearch-index; do
  check "$c" 'sled|tokio|async-nats|reqwest'
done
# JSON as a wire format: not in the numerical crates' own dependencies. (The mesh reader parses
# glTF, whose container is JSON, through gltf-json from the bytes it is given; the crates above
# it see serde_json only through that reader.)
for c in tdsearch-spectral tdsearch-descriptor tdsearch-index; do
  check "$c" 'serde|serde_json' 1
done
# The arrow itself: no crate depends on one above it.
order=(tdsearch-mesh tdsearch-spectral tdsearch-descriptor tdsearch-index tdsearch-store tdsearch-queue tdsearch-nats tdsearch-engine tdsearch-server tdsearch)
for i in "${!order[@]}"; do
  above=$(printf '%s|' "${order[@]:$((i + 1))}"); above=${above%|}
  [ -n "$above" ] && check "${order[$i]}" "$above"
done
# Only the NATS queue crate (and what stands on it) talks to NATS; the embedded queue, the
# store and the index do not.
for c in tdsearch-queue tdsearch-store tdsearch-index tdsearch-eval; do
  check "$c" 'async-nats'
done
exit $fail
