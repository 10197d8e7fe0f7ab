#!/usr/bin/env bash
# Regenerates every golden per-cycle trace in fixtures/golden/. Run it from anywhere after every
# intended change to the core's outputs (a law, a parameter default, a telemetry field), then
# commit the new traces: `cargo test -p precut-tests --test golden` verifies each of them bit
# for bit. The runs are simulated (no clock, no threads in the core's path), so the same build
# writes the same bytes every time.
#
# - <scene>.trace: the first second of three scenes at their own seeds (29 frames, 501 cycles):
#   the reach/unveil phase with the stem visible in most frames.
# - mockup-vine-whole.trace: a whole run of the mock-up through reach, bimanual and pre-cut,
#   with the camera at 10 frames per second (fixtures/scenes/mockup-vine-10fps.json; at 30 the
#   run's 871 compact frames alone take 32 MB, over the fixtures' budget of 25 MB).
# - fault-<name>.trace: the mock-up with one core fault provoked from t = 0.1 s by changing
#   what the core is handed (`precut record --inject`, sizes from the configuration), until
#   0.4 s: one trace per fault the core latches. The clearance and the joint margin are
#   provoked from t = 0 (the arm starts in the faulty pose): a reading that jumps there mid-run
#   is an implausible measurement, and the trace would latch that fault instead. The force
#   limit is reached by a ramp the plausibility screen accepts.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q -p precut-host --bin precut
mkdir -p fixtures/golden
for scene in mockup-vine open-stem wire-near-stem; do
    target/debug/precut record --scene "$scene" --duration 1.0 --level 9 \
        --out "fixtures/golden/$scene.trace"
    echo
done
target/debug/precut record --scene fixtures/scenes/mockup-vine-10fps.json --level 9 \
    --out fixtures/golden/mockup-vine-whole.trace
echo
for fault in non-finite time-backwards frame-timeout force-limit joint-margin clearance; do
    duration=0.4
    at=0.1
    if [ "$fault" = clearance ] || [ "$fault" = joint-margin ]; then
        at=0
    fi
    # The frame timeout needs safety.frame_timeout without frames, read from the configuration.
    if [ "$fault" = frame-timeout ]; then
        timeout=$(grep -o '"frame_timeout": *[0-9.e-]*' fixtures/config/paper.json | grep -o '[0-9.e-]*$')
        duration=$(awk -v t="$timeout" 'BEGIN { printf "%.3f", 0.1 + t + 0.3 }')
    fi
    target/debug/precut record --scene mockup-vine --duration "$duration" --level 9 \
        --inject "$fault" --inject-at "$at" --out "fixtures/golden/fault-$fault.trace"
    echo
done
du -b fixtures/golden/*.trace
for f in fixtures/golden/*.trace; do
    printf '%s: ' "$f"
    target/debug/precut verify "$f" --json | tr -d '\n ' | head -c 400
    echo
done
