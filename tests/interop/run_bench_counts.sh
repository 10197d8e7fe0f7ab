#!/usr/bin/env bash
# The instruction counts of `step` and `ingest_frame` (callgrind, exact) against the limits of
# host-driver/src/bench/run.rs: `precut bench` exits 1 when a count exceeds its limit. Few timed
# calls (the times are not checked: this machine is shared); installs valgrind if missing.
set -euo pipefail
cd "$(dirname "$0")/../.."
if ! command -v valgrind >/dev/null; then
  timeout 300 apt-get update -qq
  DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq --no-install-recommends valgrind >/dev/null
fi
cargo build --release -q -p precut-host --bin precut
out=$(mktemp)
trap 'rm -f "$out"' EXIT
target/release/precut bench --json --steps 50 --ingests 5 > "$out"
python3 - "$out" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
for call in ("step", "ingest"):
    for case in ("mockup", "full", "adversarial"):
        n = d[call][case]["instructions"]
        if not isinstance(n, int):
            sys.exit(f"bench: no instruction count for {call} {case}")
        print(f"bench counts: {call} {case}: {n:,} instructions")
PY
