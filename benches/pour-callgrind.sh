#!/usr/bin/env bash
# What each pouring pass costs a CPU substep at 100 k particles (issue 26, item 8), in
# instructions: callgrind counts what a shared machine's times cannot. Each scene of
# `benches/pour.rs` runs 1 and 1 + K substeps (after one untimed) on one thread; the
# difference over K is a substep's count, averaged over the Verlet list's rebuilds.
# Prints one line a scene: instructions a substep, its extra over `plain`, and the list
# builds. Usage: benches/pour-callgrind.sh [K] [scene...]   (K = 16; all scenes)
set -euo pipefail
cd "$(dirname "$0")/.."
K=${1:-16}
shift || true
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(plain simple-fields turbulence fields removal emitting jet all)
command -v valgrind >/dev/null || { echo "needs valgrind (apt-get install valgrind)" >&2; exit 2; }
bin=$(cargo bench --locked --bench pour --no-run --message-format=json 2>/dev/null \
  | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -1)
[ -x "$bin" ] || { echo "could not build the pour bench" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
count() { # scene substeps -> instructions
  RAYON_NUM_THREADS=1 POUR_SUBSTEPS=$2 POUR_SCENE=$1 valgrind --tool=callgrind \
    --callgrind-out-file="$tmp/cg" "$bin" >"$tmp/log" 2>&1
  grep -ho 'Collected : [0-9]*' "$tmp/log" | grep -o '[0-9]*$'
}
echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(date -u +%FT%TZ), K=$K, 1 thread"
printf '%-14s %14s %10s %s\n' scene 'instr/substep' 'vs plain' 'list builds (1+K substeps)'
plain=
for s in "${scenes[@]}"; do
  a=$(count "$s" 1)
  b=$(count "$s" $((K + 1)))
  builds=$(grep -o '[0-9]* list builds' "$tmp/log" | grep -o '^[0-9]*')
  per=$(( (b - a) / K ))
  [ -n "$plain" ] || { [ "$s" = plain ] && plain=$per; }
  if [ -n "$plain" ]; then
    rel=$(awk -v p="$per" -v q="$plain" 'BEGIN { printf "%+.1f%%", 100 * (p - q) / q }')
  else
    rel=-
  fi
  printf '%-14s %14d %10s %s\n' "$s" "$per" "$rel" "$builds"
done
