#!/usr/bin/env bash
# A venv under target/ holding Python's `cbor2` (from PyPI), the client library the tests decode
# CBOR answers with (tests/it/api/negotiate.rs runs scripts/cbor_client_check.py in it). Made once,
# reused while it holds the pinned version. Prints the venv's python on its last line.
#
#   scripts/cbor2_venv.sh        # -> target/cbor2-venv/bin/python
#
# Exits 3 when python3, its venv module or pip cannot be had (no python3, no network to PyPI):
# the test then says why it skips. Any other failure exits 1.
set -euo pipefail
cd "$(dirname "$0")/.."

CBOR2_VERSION=6.3.0
VENV=${CARGO_TARGET_DIR:-target}/cbor2-venv
PY="$VENV/bin/python"

has_version() {
  [ -x "$PY" ] && "$PY" -c "import importlib.metadata as m, sys; sys.exit(m.version('cbor2') != '$CBOR2_VERSION')" 2>/dev/null
}

mkdir -p "$(dirname "$VENV")"
# one installer at a time (tests may run in parallel processes)
exec 9>"$VENV.lock"
flock 9
if ! has_version; then
  command -v python3 >/dev/null || { echo "python3 is not installed" >&2; exit 3; }
  echo "installing cbor2 $CBOR2_VERSION into $VENV" >&2
  python3 -m venv "$VENV" >&2 || { echo "python3 -m venv failed (Debian: apt-get install python3-venv)" >&2; exit 3; }
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "cbor2==$CBOR2_VERSION" >&2 \
    || { echo "pip could not install cbor2==$CBOR2_VERSION (is PyPI reachable?)" >&2; exit 3; }
  has_version || { echo "cbor2 $CBOR2_VERSION is not importable after its install" >&2; exit 1; }
fi
echo "$PY"
