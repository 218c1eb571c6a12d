#!/usr/bin/env bash
# The whole test suite: formatting, lints, unit + integration tests of both crates of the workspace
# (the service and its core, whose manifest keeps it from naming the web stack), docs,
# the property-based API test against a live server, and the deployment files (HAProxy config,
# Kubernetes base) and the service image (scripts/image_check.sh). Needs Rust, python3 (API test,
# manifest validation) and kubectl; installs Debian's haproxy, postgresql (the fleet tests start a
# throwaway cluster), iproute2 (a test's network namespace), docker.io and debootstrap (the image)
# with apt when they are missing and the script runs as root.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

# The service image builds beside the tests (it needs Docker, Debian's packages and a release
# build in a container, and CPU that the tests leave idle: its build runs at a CPU weight of 2
# against every other process's 1024); it checks the image against the host binary once
# `cargo test` has built and passed, and is reported at the end.
image_log=$(mktemp)
image_ready=$(mktemp -u)
image_pid=
cleanup() {
  rm -f "${test_log:-}" "$image_ready"
  if [ -n "$image_pid" ] && kill -0 "$image_pid" 2>/dev/null; then
    kill -TERM -- "-$image_pid" 2>/dev/null || kill -TERM "$image_pid" 2>/dev/null
    wait "$image_pid" 2>/dev/null || true
  fi
  rm -f "$image_log"
}
trap cleanup EXIT
if [ -x scripts/image_check.sh ]; then
  step "the service image: started beside the tests (scripts/image_check.sh), reported at the end"
  IMAGE_CHECK_WAIT_FOR="$image_ready" IMAGE_BUILD_CPU_SHARES=2 \
    HOST_BIN="${CARGO_TARGET_DIR:-target}/debug/evomotion" \
    setsid scripts/image_check.sh >"$image_log" 2>&1 &
  image_pid=$!
fi

step "cargo clippy --workspace --all-targets -- -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "system packages the integration tests use"
# haproxy: tests/it/api/haproxy.rs runs the shipped deploy/haproxy/haproxy.cfg (Debian's package);
# postgresql: tests/it/fleet/ start a throwaway cluster with its initdb and pg_ctl;
# iproute2: tests/it/api/proxy_trust.rs puts a client in a network namespace of its own (`ip netns`)
missing=()
command -v haproxy >/dev/null || [ -x /usr/sbin/haproxy ] || missing+=(haproxy)
ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || missing+=(postgresql)
command -v ip >/dev/null || [ -x /usr/sbin/ip ] || [ -x /sbin/ip ] || missing+=(iproute2)
if [ ${#missing[@]} -eq 0 ]; then
  echo "present"
elif [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "missing ${missing[*]} and not root with apt-get: the tests that need it print why they skip"
fi
if command -v haproxy >/dev/null || [ -x /usr/sbin/haproxy ]; then
  PATH="$PATH:/usr/sbin" haproxy -c -q -f deploy/haproxy/haproxy.cfg && echo "deploy/haproxy/haproxy.cfg is valid"
fi

step "cargo test --workspace"
# the log is kept so that a failure's panic messages can be printed again at the very end, where a
# CI page that shows only the last lines (after long backtraces) still shows them
test_log=$(mktemp)
if ! cargo test --workspace --locked 2>&1 | tee "$test_log"; then
  echo; echo "== the failed tests' panic messages (repeated from above)"
  grep -A8 -E "^---- |panicked at" "$test_log" | grep -vE "^ +[0-9]+: |^ +at " | head -n 120
  exit 1
fi
echo ready >"$image_ready"

step "cargo doc (warnings are errors)"
# --examples: the dependencies' features are then resolved with the dev-dependencies, as for the
# clippy and test builds above, so their metadata is reused (without it, cargo doc checked 46
# crates again, four minutes of a cold run)
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked --quiet --lib --examples

step "Kubernetes base: kubectl kustomize, validated against the API schemas"
scripts/kube_validate.sh

if [ -x scripts/api_fuzz.sh ]; then
  step "property-based API test (schemathesis) against a live server"
  API_FUZZ_BIN="${CARGO_TARGET_DIR:-target}/debug/evomotion" scripts/api_fuzz.sh
fi
if [ -n "$image_pid" ]; then
  step "the service image: built from the Dockerfile with no network, run as a user runs it"
  image_rc=0
  wait "$image_pid" || image_rc=$?
  image_pid=
  cat "$image_log"
  [ "$image_rc" -eq 0 ] || { echo "scripts/image_check.sh failed (rc $image_rc)"; exit 1; }
fi

echo; echo "all checks passed"
