#!/usr/bin/env bash
# Browser tests of the ropetrick app: builds the real `ropetrick` binary, starts `ropetrick serve`
# on a free 127.0.0.1 port with a temporary data directory and one worker, and runs the
# playwright-core tests (node --test) in Debian's headless Chromium against it. Stops the server
# it started, whatever happens, and exits non-zero when a test fails.
#
# Environment:
#   ROPETRICK_BIN          use this binary instead of building one (cargo build -p ropetrick -p ropetrick-learn)
#   CARGO_TARGET_DIR       where cargo builds (default: <repo>/target)
#   BROWSER_SHOTS_DIR      where the screenshots go (default: <repo>/target-browser-shots)
#   CHROMIUM               the browser (default: /usr/bin/chromium, installed with apt if missing)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$here"

export CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"
if [ ! -x "$CHROMIUM" ]; then
    echo "browser tests: installing Debian's chromium" >&2
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    fi
fi

# playwright-core only: it drives the system Chromium and downloads no browser of its own.
npm ci --no-audit --no-fund --loglevel=error

if [ -z "${ROPETRICK_BIN:-}" ]; then
    # shellcheck source=/dev/null
    source "$root/scripts/torch-env.sh"
    target_dir="${CARGO_TARGET_DIR:-$root/target}"
    (cd "$root" && cargo build -p ropetrick -p ropetrick-learn --locked --quiet)
    ROPETRICK_BIN="$target_dir/debug/ropetrick"
fi
[ -x "$ROPETRICK_BIN" ] || { echo "browser tests: no ropetrick binary at $ROPETRICK_BIN" >&2; exit 1; }

export BROWSER_SHOTS_DIR="${BROWSER_SHOTS_DIR:-$root/target-browser-shots}"
mkdir -p "$BROWSER_SHOTS_DIR"

data_dir="$(mktemp -d -t ropetrick-browser-XXXXXX)"
port="$(node -e 'const s=require("net").createServer().listen(0,"127.0.0.1",()=>{console.log(s.address().port);s.close()})')"
log="$data_dir/serve.log"
server_pid=""

stop_server() {
    if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
        # serve stops its workers on SIGTERM; give it a while, then end its whole process group.
        kill -TERM "$server_pid" 2>/dev/null || true
        for _ in $(seq 1 100); do
            kill -0 "$server_pid" 2>/dev/null || break
            sleep 0.2
        done
        kill -KILL -- "-$server_pid" 2>/dev/null || true
    fi
    rm -rf "$data_dir"
}
trap stop_server EXIT

# setsid: the server and its worker children get their own process group, ended together above.
setsid "$ROPETRICK_BIN" serve --bind "127.0.0.1:$port" --data-dir "$data_dir/data" --workers 1 >"$log" 2>&1 &
server_pid=$!
export BASE_URL="http://127.0.0.1:$port/"

for _ in $(seq 1 150); do
    if curl -fsS "${BASE_URL}readyz" >/dev/null 2>&1; then break; fi
    if ! kill -0 "$server_pid" 2>/dev/null; then
        echo "browser tests: ropetrick serve exited early; its log:" >&2
        cat "$log" >&2
        exit 1
    fi
    sleep 0.2
done
curl -fsS "${BASE_URL}readyz" >/dev/null || { echo "browser tests: server not ready; log:" >&2; cat "$log" >&2; exit 1; }

status=0
node --test --test-concurrency=1 --test-reporter=spec app.test.mjs || status=$?
if [ "$status" != 0 ]; then
    echo "browser tests: failed; last lines of the server log:" >&2
    tail -n 60 "$log" >&2
fi
echo "browser tests: screenshots in $BROWSER_SHOTS_DIR"
exit "$status"
