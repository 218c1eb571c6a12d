#!/usr/bin/env bash
# docs/RESULTS.md "Against peers": generated vs the ProMP peer (DFKI movement_primitives 0.9.1, through
# scripts/promp_peer.sh) vs minimum jerk (quintic) vs the real reach, on
#   1. leave-one-subject-out on db_snapshots/human.json,
#   2. leave-one-subject-out on db_snapshots/default.json (ProMP trained on the evolved primitives, and
#      a second ProMP trained on the same ids' human reaches of human.json),
#   3. the 4-unseen-people split: ADL009-ADL012 held out of import and evolution; generated from the
#      8 people's database and from its evolution (6 generations), each with a ProMP trained on the
#      database it is compared with.
# Each table is the `--markdown` output of `evomotion quality loso|holdout --peer ...`; the case
# exports, peer files and snapshots stay in the work folder for inspection.
#
#   scripts/against_peers.sh [WORK_DIR]          # default target/against-peers
#   EVOMOTION_BIN=target/release/evomotion scripts/against_peers.sh
#   scripts/against_peers.sh --robot robots/panda.toml [WORK_DIR]   # default target/against-peers-panda
#
# With --robot, the robot's own databases are built first in WORK_DIR (the README's commands:
# `demos import --robot PROFILE --structure general:9`, then `evolve --generations 6`), and the two
# leave-one-subject-out tables (1. and 2.) are made on them.
#
# Takes minutes: every ProMP is learned by the package's EM (one per LOSO fold), and the first run
# builds the Python venv (see scripts/promp_peer.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

ROBOT=
if [ "${1:-}" = --robot ]; then
  ROBOT=${2:?--robot needs a profile, e.g. robots/panda.toml}
  shift 2
fi
if [ -n "$ROBOT" ]; then
  WORK=${1:-target/against-peers-$(basename "$ROBOT" .toml)}
else
  WORK=${1:-target/against-peers}
fi
mkdir -p "$WORK"
if [ -n "${EVOMOTION_BIN:-}" ]; then
  BIN=$EVOMOTION_BIN
else
  cargo build --locked --bin evomotion
  BIN=${CARGO_TARGET_DIR:-target}/debug/evomotion
fi
STAMP=2026-12-13T00:00:00Z

# loso NAME SNAPSHOT [EXTRA_PEER_CASES]: cases, ProMP, table
loso() {
  local name=$1 snapshot=$2 human_cases=${3:-}
  "$BIN" quality loso --snapshot "$snapshot" --cases-out "$WORK/$name-cases.json" >/dev/null
  scripts/promp_peer.sh "$WORK/$name-cases.json" --out "$WORK/$name-promp.json"
  local peers=(--peer "promp=$WORK/$name-promp.json")
  if [ -n "$human_cases" ]; then
    scripts/promp_peer.sh "$WORK/$name-cases.json" --primitives-from "$human_cases" \
      --out "$WORK/$name-promp-human.json"
    peers+=(--peer "promp-human=$WORK/$name-promp-human.json")
  fi
  "$BIN" quality loso --snapshot "$snapshot" "${peers[@]}" --markdown >"$WORK/$name.md"
  # the same reaches asked with optimize: true (same start and final postures, so the same peers)
  "$BIN" quality loso --snapshot "$snapshot" "${peers[@]}" --optimize --markdown \
    >"$WORK/$name-optimize.md"
}

# holdout NAME SNAPSHOT REACHES
holdout() {
  local name=$1 snapshot=$2 reaches=$3
  "$BIN" quality holdout --snapshot "$snapshot" --reaches "$reaches" \
    --cases-out "$WORK/$name-cases.json" >/dev/null
  scripts/promp_peer.sh "$WORK/$name-cases.json" --out "$WORK/$name-promp.json"
  "$BIN" quality holdout --snapshot "$snapshot" --reaches "$reaches" \
    --peer "promp=$WORK/$name-promp.json" --markdown >"$WORK/$name.md"
  "$BIN" quality holdout --snapshot "$snapshot" --reaches "$reaches" \
    --peer "promp=$WORK/$name-promp.json" --optimize --markdown >"$WORK/$name-optimize.md"
}

if [ -n "$ROBOT" ]; then
  "$BIN" demos import --robot "$ROBOT" --structure general:9 --out "$WORK/human.json" \
    >"$WORK/import.json"
  "$BIN" evolve --from "$WORK/human.json" --generations 6 --id default --created-at "$STAMP" \
    --threads 2 --json --out "$WORK/default.json" >"$WORK/evolve.json"
  loso loso-human "$WORK/human.json"
  loso loso-default "$WORK/default.json" "$WORK/loso-human-cases.json"
  for name in loso-human loso-default; do
    printf '\n## %s (%s)\n\n' "$name" "$ROBOT"
    cat "$WORK/$name.md"
    printf '\n## %s, optimize: true (the default hand band)\n\n' "$name"
    cat "$WORK/$name-optimize.md"
  done
  exit 0
fi

loso loso-human db_snapshots/human.json
loso loso-default db_snapshots/default.json "$WORK/loso-human-cases.json"

"$BIN" demos import --exclude-subjects ADL009,ADL010,ADL011,ADL012 --structure general:9 --id seen-8 \
  --out "$WORK/seen8.json" >/dev/null
"$BIN" demos import --subjects ADL009,ADL010,ADL011,ADL012 --id new-4 \
  --out "$WORK/new4.json" >/dev/null
"$BIN" evolve --from "$WORK/seen8.json" --generations 6 --id seen-8-evolved \
  --created-at "$STAMP" --out "$WORK/seen8-evolved.json" >/dev/null
holdout unseen4-human "$WORK/seen8.json" "$WORK/new4.json"
holdout unseen4-evolved "$WORK/seen8-evolved.json" "$WORK/new4.json"

for name in loso-human loso-default unseen4-human unseen4-evolved; do
  printf '\n## %s\n\n' "$name"
  cat "$WORK/$name.md"
  printf '\n## %s, optimize: true (the default hand band)\n\n' "$name"
  cat "$WORK/$name-optimize.md"
done
