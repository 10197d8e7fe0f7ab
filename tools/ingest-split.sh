#!/usr/bin/env bash
# Perception's and the pair index's shares of one `ingest_frame` call, per bench case, from
# callgrind's inclusive counts: writes docs/bench/ingest-split.json.
#   cargo build --release -p precut-host && tools/ingest-split.sh [target/release/precut]
set -euo pipefail
exe=${1:-target/release/precut}
out=docs/bench/ingest-split.json
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
{
  echo "{"
  first=1
  for case in mockup full adversarial; do
    valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*callgrind_ingest*' \
      --callgrind-out-file="$tmp/$case.out" "$exe" bench --once --case "$case" --call ingest \
      >/dev/null 2>&1
    ann=$(callgrind_annotate --inclusive=yes "$tmp/$case.out" 2>/dev/null)
    count() { echo "$ann" | grep -E "$1" | head -1 | awk '{gsub(",","",$1); print $1}'; }
    total=$(count 'PROGRAM TOTALS')
    perceive=$(count 'perception::perceive \[')
    build=$(count 'PairIndex::build \[')
    [ -n "$total" ] && [ -n "$perceive" ] && [ -n "$build" ] || { echo "no counts for $case" >&2; exit 1; }
    [ $first = 1 ] || echo ","
    first=0
    printf '  "%s": {"instructions": %s, "perceive": %s, "pair_index_build": %s, "perceive_share": %s}' \
      "$case" "$total" "$perceive" "$build" "$(python3 -c "print(round($perceive/$total, 4))")"
  done
  echo
  echo "}"
} > "$tmp/split.json"
mv "$tmp/split.json" "$out"
echo "ingest-split: wrote $out" >&2
