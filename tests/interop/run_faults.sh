#!/usr/bin/env bash
# Faults in the field: every fault of the proxy at one level against `precut run --sim`, and bit
# flips in actual_q at 1 per 1,000 packages for 60 s of loop time (host-driver/tests/fault_table.rs,
# real time, one at a time). With WRITE_DOC=1 the tables of docs/reliability.md are rewritten
# from these runs.
#
# usage: tests/interop/run_faults.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
if [[ "${WRITE_DOC:-0}" == 1 ]]; then
  export PRECUT_RELIABILITY_DOC=docs/reliability.md
fi
cargo test -p precut-host --test fault_table -- --ignored --test-threads 1 --nocapture
