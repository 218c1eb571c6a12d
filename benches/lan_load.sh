#!/usr/bin/env bash
# The LAN benchmark: answers per second and p99 of POST /generate (1 s at 100 Hz) at 32
# connections, for JSON, JSON+zstd, CBOR and CBOR+zstd, over a veth pair between two network
# namespaces shaped to 1 Gbit/s with tc, and over loopback. A benchmark, not a test.
#
#   benches/lan_load.sh [seconds per run, default 10] [rate, default 1gbit]
#   LAN_BIN=target/release/evomotion benches/lan_load.sh 5     # a binary already built
#   LAN_BIN=/tmp/evomotion-before LAN_CASES=json benches/lan_load.sh   # one case (an older binary)
#   LAN_WHERE=loopback benches/lan_load.sh 5                           # loopback only
#
# Needs root (it makes two network namespaces), iproute2 (ip, tc with the tbf qdisc) and wrk
# (installed with apt-get when missing). The namespaces, `evm-srv-PID` and `evm-cli-PID`, hold only
# the veth pair between them, with the private addresses 10.203.0.1 (server) and 10.203.0.2
# (client); nothing is routed outside them, and everything is deleted on exit. Each direction of
# the pair is shaped by a token bucket (`tbf rate 1gbit burst 128kb latency 10ms`). The server, the
# release binary over a temporary copy of db_snapshots/, runs in the server's namespace; wrk (one
# thread, 32 connections) runs in the client's namespace for the link and in the server's for
# loopback. Both share the machine's cores, as in benches/http_load.sh. Each line also gives the
# bytes of one answer as sent (`curl`'s download size), the server's and wrk's CPU time (user +
# system, from /proc) per answer over the run, and the machine's soft-interrupt time per answer
# (the network stack's work that no process is charged for; the whole machine's, so other work
# on it counts too).
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-10}
RATE=${2:-1gbit}
[ "$(id -u)" -eq 0 ] || { echo "needs root: it makes network namespaces"; exit 1; }
command -v ip >/dev/null && command -v tc >/dev/null || { echo "needs iproute2 (ip, tc)"; exit 1; }
if ! command -v wrk >/dev/null; then
  command -v apt-get >/dev/null || { echo "wrk is missing"; exit 1; }
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends wrk
fi
if [ -n "${LAN_BIN:-}" ]; then
  BIN=$LAN_BIN
else
  cargo build --locked --release --bin evomotion
  BIN="${CARGO_TARGET_DIR:-target}/release/evomotion"
fi
BIN=$(realpath "$BIN")

NS_S=evm-srv-$$
NS_C=evm-cli-$$
VETH_S=evms$$
VETH_C=evmc$$
ADDR_S=10.203.0.1
ADDR_C=10.203.0.2
PORT=8080
WORK=$(mktemp -d)
PID=
cleanup() {
  if [ -n "$PID" ]; then kill -TERM "$PID" 2>/dev/null || true; wait "$PID" 2>/dev/null || true; fi
  ip netns del "$NS_S" 2>/dev/null || true
  ip netns del "$NS_C" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT
in_s() { ip netns exec "$NS_S" "$@"; }
in_c() { ip netns exec "$NS_C" "$@"; }

ip netns add "$NS_S"
ip netns add "$NS_C"
ip link add "$VETH_S" type veth peer name "$VETH_C"
ip link set "$VETH_S" netns "$NS_S"
ip link set "$VETH_C" netns "$NS_C"
ip -n "$NS_S" addr add "$ADDR_S/30" dev "$VETH_S"
ip -n "$NS_C" addr add "$ADDR_C/30" dev "$VETH_C"
for ns in "$NS_S" "$NS_C"; do ip -n "$ns" link set lo up; done
ip -n "$NS_S" link set "$VETH_S" up
ip -n "$NS_C" link set "$VETH_C" up
tc -n "$NS_S" qdisc add dev "$VETH_S" root tbf rate "$RATE" burst 128kb latency 10ms
tc -n "$NS_C" qdisc add dev "$VETH_C" root tbf rate "$RATE" burst 128kb latency 10ms

mkdir -p "$WORK/s"; cp db_snapshots/*.json "$WORK/s/"
START=default.json
[ -f "$WORK/s/$START" ] || START=$(cd "$WORK/s" && ls *.json | head -1)
# not through in_s: $! must be the server itself (ip netns exec execs it), for its CPU time and kill
ip netns exec "$NS_S" env RUST_LOG=warn "$BIN" serve --addr "0.0.0.0:$PORT" --snapshot-dir "$WORK/s" \
  --snapshot "$WORK/s/$START" >"$WORK/log" 2>&1 &
PID=$!
LOOP="http://127.0.0.1:$PORT"
LAN="http://$ADDR_S:$PORT"
for _ in $(seq 100); do in_c curl -fs "$LAN/readyz" >/dev/null 2>&1 && break; sleep 0.1; done
in_c curl -fs "$LAN/readyz" >/dev/null || { echo "the server did not answer over the link"; cat "$WORK/log"; exit 1; }

# a covered target (the middle of the active snapshot's conditions box), 1 s at 100 Hz
ACTIVE=$(in_s curl -fs "$LOOP/readyz" | python3 -c 'import json,sys; print(json.load(sys.stdin)["snapshot"]["id"])')
TARGET=$(in_s curl -fs "$LOOP/snapshots/$ACTIVE" | python3 -c '
import json, sys
p = json.load(sys.stdin)["summary"]["primitives"]
print(json.dumps([(a + b) / 2 for a, b in zip(p["conditions_min"], p["conditions_max"])]))')
BODY="{\"target\":$TARGET,\"duration\":1.0,\"rate_hz\":100.0}"
export BODY
echo "body: $BODY; link: veth $VETH_S <-> $VETH_C, tbf $RATE each way; $SECS s a run"

# case name, Accept, Accept-Encoding
CASES=()
for c in ${LAN_CASES:-json json+zstd cbor cbor+zstd}; do
  case $c in
    json) CASES+=("json|application/json|identity") ;;
    json+zstd) CASES+=("json+zstd|application/json|zstd") ;;
    cbor) CASES+=("cbor|application/cbor|identity") ;;
    cbor+zstd) CASES+=("cbor+zstd|application/cbor|zstd") ;;
    *) echo "unknown case $c (json, json+zstd, cbor, cbor+zstd)"; exit 1 ;;
  esac
done
RESULTS="$WORK/results"
# the server's CPU time (user + system, clock ticks) from /proc, to divide by the answers of a run
TICKS=$(getconf CLK_TCK)
cpu_ticks() { awk '{print $14 + $15}' "/proc/$PID/stat"; }
# the whole machine's time in soft interrupts (the network stack's receive and transmit work,
# charged to no process), from /proc/stat
softirq_ticks() { awk '/^cpu / {print $8}' /proc/stat; }
for where in ${LAN_WHERE:-lan loopback}; do
  for case in "${CASES[@]}"; do
    IFS='|' read -r name accept encoding <<<"$case"
    if [ "$where" = lan ]; then run=in_c; url="$LAN/generate"; else run=in_s; url="$LOOP/generate"; fi
    bytes=$($run curl -fs -o /dev/null -w '%{size_download}' -H 'content-type: application/json' \
      -H "accept: $accept" -H "accept-encoding: $encoding" -d "$BODY" "$url")
    cpu0=$(cpu_ticks)
    irq0=$(softirq_ticks)
    # wrk in the background, for its own CPU time (ip netns exec execs it: $! is wrk)
    ip netns exec "$([ "$where" = lan ] && echo "$NS_C" || echo "$NS_S")" wrk -t1 -c32 -d"${SECS}s" \
      --latency -H "Accept: $accept" -H "Accept-Encoding: $encoding" -s benches/http_load.lua \
      "$url" >"$WORK/wrk.out" &
    wrk_pid=$!
    wrk_ticks=0
    while kill -0 "$wrk_pid" 2>/dev/null; do
      t=$(awk '{print $14 + $15}' "/proc/$wrk_pid/stat" 2>/dev/null) && wrk_ticks=$t
      sleep 0.2
    done
    wait "$wrk_pid"
    out=$(cat "$WORK/wrk.out")
    cpu1=$(cpu_ticks)
    irq1=$(softirq_ticks)
    rps=$(awk '/^Requests\/sec/ {print $2}' <<<"$out")
    count=$(awk '/requests in/ {print $1}' <<<"$out")
    p99=$(awk '/^p50 / {print $8}' <<<"$out")
    fails=$(awk '/^non-200 answers/ {print $3}' <<<"$out")
    mbit=$(python3 -c "print(round($rps * $bytes * 8 / 1e6))")
    cpu_us=$(python3 -c "print(round(($cpu1 - $cpu0) / $TICKS / max($count, 1) * 1e6))")
    wrk_us=$(python3 -c "print(round($wrk_ticks / $TICKS / max($count, 1) * 1e6))")
    irq_us=$(python3 -c "print(round(($irq1 - $irq0) / $TICKS / max($count, 1) * 1e6))")
    printf '%-9s %-10s %6s bytes  %8s answers/s  p99 %7s ms  %5s Mbit/s  server CPU %4s us/answer  wrk %3s us  softirq %3s us  non-200 %s\n' \
      "$where" "$name" "$bytes" "$rps" "$p99" "$mbit" "$cpu_us" "$wrk_us" "$irq_us" "$fails" | tee -a "$RESULTS"
  done
done
echo
echo "== summary ($(nproc) cores, $(git rev-parse --short HEAD 2>/dev/null || echo '?'))"
cat "$RESULTS"
if ! kill -0 "$PID" 2>/dev/null; then echo "the server died; its log:"; cat "$WORK/log"; exit 1; fi
