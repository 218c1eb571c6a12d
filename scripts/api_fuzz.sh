#!/usr/bin/env bash
# Property-based API test: schemathesis (from PyPI, in a venv under target/) against a live
# `evomotion serve` on a free loopback port, over a temporary copy of db_snapshots/.
#
# Every operation of openapi/openapi.yaml gets a bounded number of generated requests (valid and
# invalid); each answer must be documented (status, content type, headers, schema) and no answer
# may be a 5xx. Exits non-zero on any failure.
#
#   scripts/api_fuzz.sh                    # debug build, 25 examples per operation (~15 s)
#   API_FUZZ_EXAMPLES=100 API_FUZZ_PROFILE=release scripts/api_fuzz.sh
#   API_FUZZ_SEED=1 scripts/api_fuzz.sh    # another seed (default 20261213)
#   API_FUZZ_EXCLUDE=positive_data_acceptance scripts/api_fuzz.sh   # other left-out checks
#
# The server runs with EVOMOTION_ADMIN_TOKEN set. Two runs:
#   1. without the token: every operation, the admin ones (evolve, cancel, upload, activate) for
#      their 401 answers;
#   2. with `Authorization: Bearer <token>`: every operation authorised, so the fuzzer starts and
#      cancels evolutions and activates snapshots (state changes land in the temporary copy of
#      db_snapshots/; its uploads are all refused, as a generated object is no verified snapshot),
#      plus the stateful phase, which chains operations along the document's
#      OpenAPI links (POST /evolve -> GET/DELETE /jobs/{id}, GET /snapshots -> GET and activate
#      /snapshots/{id}, ...). The server allows at most 2 generations per job and 2 jobs at once
#      (--max-generations 2, --job-queue 1), so evolutions stay short and the rest answer 429.
#      GET /jobs/{id}/events is left out of this run: for a real job it streams until the job ends,
#      which is not a request/response the fuzzer can time (run 1 covers its 404s).
# Left-out checks: `positive_data_acceptance` (a schema-valid request can still be refused with a
# 422 for reasons a schema cannot state: an unreachable target, a joint vector whose length is not
# the robot's, a start outside the joint limits, more generations than --max-generations) and
# `use_after_free` (DELETE /jobs/{id} cancels a job; the record stays, as jobs are kept as records
# by design, so a later GET answers 200).
set -euo pipefail
cd "$(dirname "$0")/.."

SCHEMATHESIS_VERSION=4.32.5
EXAMPLES=${API_FUZZ_EXAMPLES:-25}
PROFILE=${API_FUZZ_PROFILE:-debug}
VENV=target/api-fuzz-venv
REPORT_DIR=target/api-fuzz

# --max-response-time 60: a snapshot's first report (LOSO with and without optimize, the trade-off)
# takes 10-12 s in this debug build (0.5 s in release); later ones come from the cache
if [ ! -x "$VENV/bin/schemathesis" ] || ! "$VENV/bin/schemathesis" --version | grep -q "$SCHEMATHESIS_VERSION"; then
  echo "installing schemathesis $SCHEMATHESIS_VERSION into $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$SCHEMATHESIS_VERSION"
fi

# API_FUZZ_BIN: a binary already built (scripts/test.sh passes the one `cargo test` just built, which
# saves a second dependency build whose features differ from the test build's)
if [ -n "${API_FUZZ_BIN:-}" ] && [ -x "$API_FUZZ_BIN" ]; then
  BIN="$API_FUZZ_BIN"
else
  if [ "$PROFILE" = release ]; then
    cargo build --locked --release --bin evomotion
  else
    cargo build --locked --bin evomotion
  fi
  BIN="${CARGO_TARGET_DIR:-target}/$PROFILE/evomotion"
fi

WORK=$(mktemp -d)
SERVER_PID=
# schemathesis keeps a cache in ./.schemathesis; remove it afterwards unless it was there before
KEEP_CACHE=false; [ -e .schemathesis ] && KEEP_CACHE=true
cleanup() {
  $KEEP_CACHE || rm -rf .schemathesis
  if [ -n "$SERVER_PID" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT

mkdir -p "$WORK/snapshots"
cp db_snapshots/*.json "$WORK/snapshots/"
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()')
TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(24))')
BASE="http://127.0.0.1:$PORT"

# serve the shipped default, or the first shipped snapshot where there is no default.json
START=default.json
[ -f "$WORK/snapshots/$START" ] || START=$(cd "$WORK/snapshots" && ls *.json | head -1)
EVOMOTION_ADMIN_TOKEN="$TOKEN" RUST_LOG=warn "$BIN" serve \
  --addr "127.0.0.1:$PORT" --snapshot-dir "$WORK/snapshots" --snapshot "$WORK/snapshots/$START" \
  --max-generations 2 --job-queue 1 \
  >"$WORK/server.log" 2>&1 &
SERVER_PID=$!

# wait for readiness (deadline 60 s)
python3 - "$BASE/readyz" <<'PY'
import sys, time, urllib.request
deadline = time.time() + 60
while True:
    try:
        with urllib.request.urlopen(sys.argv[1], timeout=2) as r:
            if r.status == 200:
                break
    except Exception:
        pass
    if time.time() > deadline:
        sys.exit("the server did not become ready within 60 s")
    time.sleep(0.2)
PY

fuzz_once() {
  "$VENV/bin/schemathesis" run "$BASE/openapi.json" \
    --url "$BASE" \
    --checks all \
    --exclude-checks ${API_FUZZ_EXCLUDE:-positive_data_acceptance,use_after_free} \
    --max-examples "$EXAMPLES" \
    --seed "${API_FUZZ_SEED:-20261213}" \
    --workers 2 \
    --request-timeout 30 \
    --max-response-time 60 \
    --report junit --report-dir "$REPORT_DIR" \
    "$@"
}

# One run, tried a second time only when it failed on the interpreter's own fault: CPython 3.11's
# ast.parse can raise "SystemError: AST constructor recursion depth mismatch" inside hypothesis's
# description of a strategy (the tool's fault, seen once in a suite run; no answer of the service is
# involved). Any other failure counts at once.
fuzz() {
  local log="$WORK/fuzz-run.log" rc=0
  fuzz_once "$@" 2>&1 | tee "$log" || rc=${PIPESTATUS[0]}
  if [ "$rc" -ne 0 ] && grep -q "SystemError: AST constructor recursion depth mismatch" "$log"; then
    echo "schemathesis stopped on CPython's AST recursion fault, not on an answer: running it again"
    rc=0
    fuzz_once "$@" || rc=$?
  fi
  return "$rc"
}

status=0
echo "== run 1: without the admin token"
fuzz --phases examples,coverage,fuzzing --report-junit-path "$REPORT_DIR/unauthorised.xml" || status=$?
echo "== run 2: with the admin token, stateful phase on"
fuzz --phases examples,coverage,fuzzing,stateful --report-junit-path "$REPORT_DIR/authorised.xml" \
  --header "Authorization: Bearer $TOKEN" --exclude-operation-id jobEvents || status=$?

# what the authorised run did to the server: it must have admitted evolve jobs, or it did not
# exercise the admin routes at all
python3 - "$BASE" <<'PY' || status=1
import collections, json, sys, urllib.request
base = sys.argv[1]
def get(path):
    with urllib.request.urlopen(base + path, timeout=10) as r:
        return json.load(r)
jobs = get("/jobs")["jobs"]
states = collections.Counter(j["state"] for j in jobs)
snapshots = get("/snapshots")["snapshots"]
active = [s["id"] for s in snapshots if s["active"]]
print(f"after the runs: {len(jobs)} evolve jobs {dict(states)}, {len(snapshots)} snapshots, active {active}")
if not jobs:
    sys.exit("the authorised run admitted no evolve job: the admin routes were not exercised")
PY

if ! kill -0 "$SERVER_PID" 2>/dev/null; then
  echo "the server died during the run; its log:"; cat "$WORK/server.log"; exit 1
fi
if grep -q '"level":"ERROR"\|ERROR' "$WORK/server.log"; then
  echo "the server logged errors during the run:"; grep 'ERROR' "$WORK/server.log" | head -20
  status=1
fi
exit "$status"
