#!/usr/bin/env bash
# Regenerates the golden per-cycle traces in fixtures/golden/ (issue 6). Run it from anywhere
# after every intended change to the core's outputs (a law, a parameter default, a telemetry
# field), then commit the new traces: `cargo test` verifies each of them bit for bit.
#
# Each trace is the first second of a scene at its own seed (29 frames, 501 cycles, ~6 MB):
# the stem is visible to the core in 16-18 of its frames. No scene of the suite reaches the
# bimanual phase within a window that fits the 20 MB budget (all start 0.8 m from the grape;
# the mock-up switches at 10.44 s), so the traces cover the reach/unveil phase.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q -p precut-host --bin precut
mkdir -p fixtures/golden
for scene in mockup-vine open-stem wire-near-stem; do
    target/debug/precut record --scene "$scene" --duration 1.0 --level 9 \
        --out "fixtures/golden/$scene.trace"
    echo
done
du -b fixtures/golden/*.trace
