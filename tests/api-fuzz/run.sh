#!/usr/bin/env bash
# Property-based API fuzzing: schemathesis (PyPI) against /api/openapi.json of a real
# ropetrick-server on a temporary data directory. Fails on any 5xx, on a response that does not
# match its documented schema or status codes, or on a non-problem+json error.
# Env: ROPETRICK_FUZZ_VENV (venv dir, default /tmp/ropetrick-api-fuzz-venv),
#      ROPETRICK_FUZZ_EXAMPLES (examples per operation, default 25).
set -euo pipefail
cd "$(dirname "$0")/../.."

VENV="${ROPETRICK_FUZZ_VENV:-/tmp/ropetrick-api-fuzz-venv}"
EXAMPLES="${ROPETRICK_FUZZ_EXAMPLES:-25}"
SCHEMATHESIS_VERSION="4.32.5"

if ! "$VENV/bin/schemathesis" --version 2>/dev/null | grep -q "$SCHEMATHESIS_VERSION"; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$SCHEMATHESIS_VERSION"
fi

cargo build --quiet -p server --bin ropetrick-server
BIN="${CARGO_TARGET_DIR:-target}/debug/ropetrick-server"

DATA="$(mktemp -d)"
PORT="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
LOG="$DATA/server.log"
env -u ROPETRICK_API_TOKEN "$BIN" --bind "127.0.0.1:$PORT" --data-dir "$DATA" --max-body-bytes 1048576 >"$LOG" 2>&1 &
SERVER=$!
cleanup() {
    kill -TERM "$SERVER" 2>/dev/null || true
    wait "$SERVER" 2>/dev/null || true
    rm -rf "$DATA"
}
trap cleanup EXIT

for _ in $(seq 1 100); do
    if curl -fsS "http://127.0.0.1:$PORT/readyz" >/dev/null 2>&1; then break; fi
    sleep 0.1
done
curl -fsS "http://127.0.0.1:$PORT/readyz" >/dev/null

# SSE streams stay open until the job finishes; a short read timeout ends them (schemathesis
# then reports the stream as a timeout, which is excluded below by skipping that operation).
status=0
"$VENV/bin/schemathesis" run "http://127.0.0.1:$PORT/api/openapi.json" \
    --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance \
    --exclude-path '/api/jobs/{id}/events' \
    --max-examples "$EXAMPLES" \
    --request-timeout 10 \
    --seed 1 \
    --no-color || status=$?

if [ "$status" -ne 0 ]; then
    echo "schemathesis failed (exit $status); server log tail:"
    tail -n 40 "$LOG"
fi
exit "$status"
