#!/usr/bin/env bash
# Load test of POST /generate over loopback with wrk (Debian package `wrk`): 32 connections, idle
# and while an evolve job runs. Starts the release binary on a free port over a temporary copy of
# db_snapshots/. Usage: benches/http_load.sh [seconds per run, default 10] [JSON body]
# HTTP_LOAD_BIN=path: that binary instead of building one (to compare two builds).
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-10}
command -v wrk >/dev/null || { echo "wrk is missing: apt-get install -y wrk"; exit 1; }
if [ -n "${HTTP_LOAD_BIN:-}" ]; then
  BIN=$HTTP_LOAD_BIN
else
  cargo build --locked --release --bin evomotion
  BIN="${CARGO_TARGET_DIR:-target}/release/evomotion"
fi
WORK=$(mktemp -d)
PID=
trap '[ -n "$PID" ] && kill -TERM $PID 2>/dev/null; wait 2>/dev/null; rm -rf "$WORK"' EXIT
mkdir -p "$WORK/s"; cp db_snapshots/*.json "$WORK/s/"
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
BASE="http://127.0.0.1:$PORT"
START=default.json
[ -f "$WORK/s/$START" ] || START=$(cd "$WORK/s" && ls *.json | head -1)
RUST_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --snapshot-dir "$WORK/s" --snapshot "$WORK/s/$START" \
  >"$WORK/log" 2>&1 &
PID=$!
for _ in $(seq 100); do curl -fs "$BASE/readyz" >/dev/null && break; sleep 0.1; done
# a covered target: the middle of the active snapshot's conditions box
ACTIVE=$(curl -fs "$BASE/readyz" | python3 -c 'import json,sys; print(json.load(sys.stdin)["snapshot"]["id"])')
TARGET=$(curl -fs "$BASE/snapshots/$ACTIVE" | python3 -c '
import json, sys
p = json.load(sys.stdin)["summary"]["primitives"]
print(json.dumps([(a + b) / 2 for a, b in zip(p["conditions_min"], p["conditions_max"])]))')
BODY=${2:-"{\"target\":$TARGET}"}
export BODY
echo "body: $BODY"
curl -fs -H 'content-type: application/json' -d "$BODY" "$BASE/generate" | wc -c | sed 's/^/answer bytes: /'
echo "== idle"
wrk -t1 -c32 -d"${SECS}s" --latency -s benches/http_load.lua "$BASE/generate"
echo "== while an evolve job runs"
JOB=$(curl -fs -H 'content-type: application/json' -d '{"generations":1000,"tolerance":0}' "$BASE/evolve" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
for _ in $(seq 100); do curl -fs "$BASE/jobs/$JOB" | grep -q '"state":"running"' && break; sleep 0.1; done
wrk -t1 -c32 -d"${SECS}s" --latency -s benches/http_load.lua "$BASE/generate"
curl -fs "$BASE/jobs/$JOB" | python3 -c 'import json,sys; j=json.load(sys.stdin); print("job", j["state"], "progress", j["progress"])'
curl -fs -X DELETE "$BASE/jobs/$JOB" >/dev/null
