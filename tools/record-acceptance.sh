#!/usr/bin/env bash
# The acceptance runs of `precut run --record`, back to back, writing the JSON files quoted in
# docs/verification.md into docs/verification/ (the traces themselves go to $TMPDIR):
# - a whole real-time `precut run --sim mockup-vine --record` of 60 s (the pre-cut state at
#   ≈ 29.5 s, then held: `--hold 60`, ended by `--duration 60`) and its `precut verify --json`;
# - `precut run --sim mockup-vine` without and with `--record`, alternating, ROUNDS times each,
#   60 s each in the same way, for the missed deadlines;
# - the bytes per frame of the traces (the whole run's, and the 1 s golden fixture's);
# - the bytes per frame of a whole simulated mock-up run (ideal hardware, 30 frames per second)
#   in format 2 (points) and 3 (compact frames), its frames and cycles re-encoded apart by the
#   example `trace_sizes` (frame-bytes.json); a D415-profile recording (holes, flying pixels)
#   and its verification (d415-*.json);
# - `precut verify --json` of damaged copies of an uncompressed format-3 trace: truncated, a
#   flipped byte in a compact frame, a wrong version, a forged digest (bad-input.json).
# SKIP_RT=1 skips the real-time runs (the first two items).
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${ROUNDS:-2}
TMP=${TMPDIR:-/tmp}/precut-record-acceptance
OUT=docs/verification
mkdir -p "$TMP" "$OUT"
cargo build -q -p precut-host --bin precut
P=target/debug/precut
# The loaded-VM limits (as the real-time tests): a shared 2-core machine pauses the loop for
# tens of ms at times; these keep such a pause from ending the run, so that every run reaches
# the pre-cut state and its missed deadlines are counted over the whole run.
L="--max-missed-streak 1000 --stall-cycles 250 --watchdog-hz 5 --duration 60 --hold 60"
set +e
if [ "${SKIP_RT:-0}" != 1 ]; then
$P run --sim mockup-vine $L --record "$TMP/whole.trace" --stats "$OUT/whole-run-stats.json" \
    > "$OUT/whole-run-summary.json"
$P verify "$TMP/whole.trace" --json > "$OUT/whole-run-verify.json"
echo "verify exit $?"
for i in $(seq 1 "$ROUNDS"); do
    $P run --sim mockup-vine $L --stats "$OUT/plain-$i-stats.json" > "$OUT/plain-$i-summary.json"
    $P run --sim mockup-vine $L --record "$TMP/rec-$i.trace" --stats "$OUT/record-$i-stats.json" \
        > "$OUT/record-$i-summary.json"
    $P verify "$TMP/rec-$i.trace" --json > "$OUT/record-$i-verify.json"
done
fi
$P record --scene mockup-vine --level 9 --out "$TMP/sim-whole.trace" > "$OUT/sim-whole-record.json"
cargo build -q -p precut-host --example trace_sizes
S=target/debug/examples/trace_sizes
$S "$TMP/sim-whole.trace" > "$OUT/frame-bytes.json"
if [ -f "$TMP/whole.trace" ]; then
    $S "$TMP/whole.trace" > "$OUT/whole-run-frame-bytes.json"
fi
$P record --scene mockup-vine --hardware ur5e-d415 --duration 2 --level 9 \
    --out "$TMP/d415.trace" > "$OUT/d415-record.json"
$P verify "$TMP/d415.trace" --json > "$OUT/d415-verify.json"
$P record --scene mockup-vine --duration 0.1 --level 0 --out "$TMP/plain.trace" > /dev/null
python3 - "$P" "$TMP" "$OUT" <<'PY'
import json, struct, subprocess, sys
p, tmp, out = sys.argv[1:4]
b = bytearray(open(f"{tmp}/plain.trace", "rb").read())
# Header: 72 fixed bytes, the scene name and the configuration (each u32 length first).
n = struct.unpack_from("<I", b, 72)[0]
hl = 76 + n + 4 + struct.unpack_from("<I", b, 76 + n)[0]
def skip_values(at):
    k = struct.unpack_from("<H", b, at)[0]
    at += 2
    for _ in range(k):
        t = b[at]; at += 1
        at += {1: 8, 2: 8, 3: 1}.get(t, 0) or 1 + b[at]
    return at
# Walk the step records (kind S: t and 27 measurements, then the outputs) to the first frame.
at, index = hl, 0
while b[at] == ord("S"):
    at = skip_values(at + 1 + 8 + 27 * 8)
    index += 1
assert b[at] == ord("F") and b[at + 9] == 1, "the first frame is not compact"
image = at + 1 + 8 + 1 + 80 + 8
def run(name, data):
    path = f"{tmp}/bad-{name}.trace"
    open(path, "wb").write(data)
    r = subprocess.run([p, "verify", path, "--json"], capture_output=True, text=True)
    return {"damage": name, "exit": r.returncode, "verify": json.loads(r.stdout)}
rows = [run("none", b)]
rows.append(run("truncated inside the first frame", b[: image + 500]))
# The image: its fixed part (102 bytes), the validity bits, the stem bits, the depth planes.
w, h = struct.unpack_from("<HH", b, image + 9)
mask = (w * h + 7) // 8
valid = sum(bin(x).count("1") for x in b[image + 102 : image + 102 + mask])
planes = image + 102 + mask + (valid + 7) // 8
v = bytearray(b); v[image + 102 + mask // 2] ^= 0x08
rows.append(run("flipped byte in the first frame's validity bits", v))
v = bytearray(b); v[planes + valid + valid // 2] ^= 0x08
rows.append(run("flipped byte in the first frame's depths", v))
v = bytearray(b); v[8] = 9
rows.append(run("version 9", v))
v = bytearray(b); v[image + 1] ^= 0xFF
rows.append(run("forged digest of the first frame", v))
report = {"file": "precut record --scene mockup-vine --duration 0.1 --level 0",
          "first_frame": {"record": index, "file_byte": at}, "cases": rows}
with open(f"{out}/bad-input.json", "w") as f:
    json.dump(report, f, indent=1)
    f.write("\n")
print(json.dumps([(r["damage"], r["exit"], r["verify"].get("error")) for r in rows], indent=1))
PY
set -e
python3 - "$OUT" "$TMP" "$ROUNDS" <<'PY'
import json, os, sys
out, tmp, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
def j(name):
    with open(os.path.join(out, name)) as f:
        return json.load(f)
rows = []
for kind in ("plain", "record"):
    for i in range(1, rounds + 1):
        s, st = j(f"{kind}-{i}-summary.json"), j(f"{kind}-{i}-stats.json")
        rows.append({"run": f"{kind}-{i}", "record": kind == "record", "cycles": st["cycles"],
                     "missed_deadlines": st["missed_deadlines"], "fault": s.get("fault"),
                     "duration_s": s["duration_s"], "reached_precut": s["reached_precut"],
                     "record_truncated": st["record_truncated"],
                     "compute_us": st["compute_us"], "wakeup_latency_us": st["wakeup_latency_us"]})
w = j("whole-run-verify.json")
size = os.path.getsize(os.path.join(tmp, "whole.trace"))
fx = "fixtures/golden/mockup-vine.trace"
report = {
    "whole_run": {"trace_bytes": size, "frames": w["frames"], "cycles": w["cycles"],
                  "bytes_per_frame_incl_cycles": size / max(w["frames"], 1),
                  "result": w["result"], "truncated": w["truncated"],
                  "phases_seen": w["phases_seen"]},
    "whole_run_frames": j("whole-run-frame-bytes.json"),
    "golden_mockup_1s": {"file": fx, "bytes": os.path.getsize(fx)},
    "sim_whole_run_frames": j("frame-bytes.json"),
    "d415": {"record": j("d415-record.json"), "verify": j("d415-verify.json")},
    "bad_input": [(c["damage"], c["exit"]) for c in j("bad-input.json")["cases"]],
    "runs": rows,
}
with open(os.path.join(out, "acceptance.json"), "w") as f:
    json.dump(report, f, indent=1)
    f.write("\n")
print(json.dumps(report, indent=1))
PY
