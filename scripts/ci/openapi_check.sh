#!/usr/bin/env bash
# The API contract, checked two ways: the document `tdsearch openapi` prints (what
# GET /v1/openapi.json serves) must be a valid OpenAPI 3.1 document for a real validator
# (openapi-spec-validator from PyPI, installed into a venv under target/ on first use), and
# the end-to-end tests fail on any response the document does not declare
# (tdsearch_http_undocumented_responses_total, crates/server/src/contract.rs).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${TDSEARCH_BIN:-target/ci/tdsearch}
VENV=${OPENAPI_VENV:-target/openapi-venv}
if [ ! -x "$VENV/bin/openapi-spec-validator" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check 'openapi-spec-validator>=0.7,<0.8'
fi
"$BIN" openapi > target/openapi.json
"$VENV/bin/openapi-spec-validator" target/openapi.json
