#!/usr/bin/env bash
# The headless-browser test of the web page (tests/browser), against the real `tdsearch serve`.
# Builds nothing: give it the built binary in TDSEARCH_BIN (default target/ci/tdsearch, then
# target/debug/tdsearch). Installs what it needs: Debian's chromium via apt when missing, and
# the pinned npm packages of tests/browser (npm ci, from package-lock.json).
# Screenshots and the server log land in tests/browser/artifacts/.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT="$PWD"

if [ -z "${TDSEARCH_BIN:-}" ]; then
  for candidate in "$ROOT/target/ci/tdsearch" "$ROOT/target/debug/tdsearch"; do
    if [ -x "$candidate" ]; then TDSEARCH_BIN="$candidate"; break; fi
  done
fi
if [ -z "${TDSEARCH_BIN:-}" ] || [ ! -x "$TDSEARCH_BIN" ]; then
  echo "browser test: no tdsearch binary (set TDSEARCH_BIN or run: cargo build -p tdsearch)" >&2
  exit 1
fi
export TDSEARCH_BIN

CHROMIUM_BIN="${CHROMIUM_BIN:-/usr/bin/chromium}"
if [ ! -x "$CHROMIUM_BIN" ]; then
  echo "== installing chromium (apt)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends chromium >/dev/null
fi
export CHROMIUM_BIN
"$CHROMIUM_BIN" --version || true

command -v node >/dev/null || { echo "browser test: node is not installed" >&2; exit 1; }
cd "$ROOT/tests/browser"
if [ ! -d node_modules/playwright-core ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then
  echo "== npm ci (tests/browser)"
  npm ci --no-audit --no-fund --loglevel=error
fi
rm -rf artifacts && mkdir -p artifacts
echo "== browser test (node --test) with $TDSEARCH_BIN"
status=0
node --test --test-reporter=spec --test-reporter-destination=stdout \
  --test-reporter=tap --test-reporter-destination=artifacts/results.tap test.mjs meshparse.test.mjs || status=$?
# One plain closing line with the counts (from the TAP copy of the results).
count() { sed -n "s/^# $1 \([0-9][0-9]*\)$/\1/p" artifacts/results.tap | tail -n 1; }
echo "browser: $(count pass || true) passed, $(count fail || true) failed, $(count skipped || true) skipped"
exit "$status"
