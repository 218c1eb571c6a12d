#!/usr/bin/env bash
# The whole test suite: formatting, lints, unit + integration tests, docs, the architecture rule,
# and the property-based API test against a live server. Needs only Rust (and python3 for the API test).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy --all-targets -- -D warnings"
cargo clippy --all-targets --locked -- -D warnings

step "cargo test"
cargo test --locked

step "cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --locked --quiet

step "the domain core does not import the web edge"
core="src/robot src/motion src/database src/demos src/evolve src/generate src/quality src/snapshot/format.rs src/snapshot/mod.rs src/snapshot/store.rs src/report"
existing=$(ls -d $core 2>/dev/null || true)
if grep -rnE '^\s*use (axum|tokio|hyper|tower)|(axum|tokio|hyper|tower_http)::' $existing; then
  echo "the core must not name axum, tokio, hyper or tower (STYLE.md §1)"; exit 1
fi
echo ok

if [ -x scripts/api_fuzz.sh ]; then
  step "property-based API test (schemathesis) against a live server"
  API_FUZZ_BIN="${CARGO_TARGET_DIR:-target}/debug/evomotion" scripts/api_fuzz.sh
fi
echo; echo "all checks passed"
