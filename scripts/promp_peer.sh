#!/usr/bin/env bash
# The ProMP peer (scripts/promp_peer.py) in a virtual environment under target/ with the pinned DFKI
# movement_primitives from PyPI (and numpy, which its ProMP needs but its package does not declare).
#
#   scripts/promp_peer.sh CASES.json --out PEER.json [--weights 10] [--primitives-from OTHER.json]
#
# CASES.json comes from `evomotion quality loso|holdout --cases-out CASES.json`; PEER.json goes back
# with `evomotion quality loso|holdout --peer promp=PEER.json`. The first run builds the venv
# (movement_primitives 0.9.1 ships no wheel for every Python: pip compiles its Cython part, several
# minutes on 2 cores); later runs reuse it.
set -euo pipefail
cd "$(dirname "$0")/.."

MOVEMENT_PRIMITIVES_VERSION=0.9.1
NUMPY_VERSION=2.2.6
VENV=${PROMP_VENV:-target/promp-venv}

if ! "$VENV/bin/python" -c "import movement_primitives, numpy, sys; sys.exit(movement_primitives.__version__ != '$MOVEMENT_PRIMITIVES_VERSION' or numpy.__version__ != '$NUMPY_VERSION')" 2>/dev/null; then
  echo "installing movement_primitives $MOVEMENT_PRIMITIVES_VERSION and numpy $NUMPY_VERSION into $VENV" >&2
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check \
    "numpy==$NUMPY_VERSION" "movement_primitives==$MOVEMENT_PRIMITIVES_VERSION"
fi

# one BLAS thread: the package's EM inverts many 70x70 matrices, and numpy's threaded BLAS on a shared
# 2-core machine spends more time contending than computing (one fold: 146 s threaded, 8.5 s not)
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
exec "$VENV/bin/python" scripts/promp_peer.py "$@"
