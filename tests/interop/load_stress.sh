#!/usr/bin/env bash
# The control loop under load: `precut run --sim SCENE` for 60 s while stress-ng loads both
# cores, once with SCHED_FIFO for the control thread (and the emulators just below it) and once
# without (SCHED_OTHER: the run is started without CAP_SYS_NICE and with an RT limit of 0, so
# its sched_setscheduler fails and it warns and continues).
# Writes docs/load.json: missed deadlines and the wake-up latency percentiles of each run.
# With RELAX=1 the run uses fixtures/config/paper.json with the rules that would end it before
# SECONDS relaxed, so that the loop is measured for the whole time: the pre-cut state needs 60 s
# of held tolerances (coordination.precut_hold, force_channel.window: their largest), and a
# frame may be 60 s late (safety.frame_timeout: the camera thread runs at normal priority and
# starves under the load). Pass the stop rules of the host in RUN_ARGS.
#
# usage: [RELAX=1] [RUN_ARGS="--max-missed-streak 1000000 ..."] tests/interop/load_stress.sh PRECUT_BINARY [OUT_JSON] [SCENE] [SECONDS]
set -euo pipefail
bin=${1:?usage: load_stress.sh PRECUT_BINARY [OUT_JSON] [SCENE] [SECONDS]}
out=${2:-docs/load.json}
scene=${3:-dense-canopy}
secs=${4:-60}
if ! command -v stress-ng >/dev/null; then
  apt-get update -qq && apt-get install -y -qq stress-ng >/dev/null
fi
tmp=$(mktemp -d /tmp/precut-load.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
relax_args=""
if [[ "${RELAX:-0}" == 1 ]]; then
  python3 - "$(dirname "$0")/../../fixtures/config/paper.json" "$tmp/relaxed.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
c["coordination"]["precut_hold"] = 60.0
c["force_channel"]["window"] = 60.0
c["safety"]["frame_timeout"] = 60.0
json.dump(c, open(sys.argv[2], "w"), indent=2)
PY
  relax_args="--config $tmp/relaxed.json"
fi
run_one() { # name, then the command prefix
  local name=$1; shift
  # What else the (shared) machine ran: its 1-minute load average before stress-ng starts.
  cut -d' ' -f1 /proc/loadavg >"$tmp/$name.loadavg"
  stress-ng --cpu 2 --cpu-load 100 --timeout $((secs + 20))s --quiet &
  local sp=$!
  sleep 1
  set +e
  # shellcheck disable=SC2086
  "$@" "$bin" run --sim "$scene" --duration "$secs" --stats "$tmp/$name.stats.json" ${RUN_ARGS:-} $relax_args \
    >"$tmp/$name.summary.json" 2>"$tmp/$name.stderr"
  echo $? >"$tmp/$name.rc"
  set -e
  kill "$sp" 2>/dev/null || true
  wait "$sp" 2>/dev/null || true
}
run_one fifo env
# Without SCHED_FIFO, for the control thread and the emulators alike.
run_one other prlimit --rtprio=0 -- setpriv --bounding-set=-sys_nice --inh-caps=-sys_nice --
python3 - "$tmp" "$out" "$scene" "$secs" "$(nproc)" <<'PY'
import json, os, sys, pathlib
tmp, out, scene, secs, ncpu = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
rows = {}
for name in ("fifo", "other"):
    d = pathlib.Path(tmp)
    st = json.loads((d / f"{name}.stats.json").read_text())
    sm = json.loads((d / f"{name}.summary.json").read_text() or "{}")
    rows[name] = {
        "exit_code": int((d / f"{name}.rc").read_text()),
        "loadavg_1min_before": float((d / f"{name}.loadavg").read_text()),
        "fault": sm.get("fault"),
        "realtime": st["realtime"],
        "cycles": st["cycles"],
        "loop_seconds": st["cycles"] * st["period_us"] * 1e-6,
        "missed_deadlines": st["missed_deadlines"],
        "longest_miss_streak": st["longest_miss_streak"],
        "wakeup_latency_us": st["wakeup_latency_us"],
        "compute_us": st["compute_us"],
        "emulator_late_ticks": sm.get("emulator_late_ticks"),
    }
doc = {
    "command": f"RELAX={os.environ.get('RELAX', '0')} RUN_ARGS={os.environ.get('RUN_ARGS', '')!r} tests/interop/load_stress.sh PRECUT {out} {scene} {int(secs)}",
    "load": "stress-ng --cpu 2 --cpu-load 100 (both cores), plus whatever else the machine ran (loadavg_1min_before)",
    "cpus": ncpu,
    "scene": scene,
    "requested_seconds": secs,
    "runs": rows,
}
pathlib.Path(out).write_text(json.dumps(doc, indent=2) + "\n")
print(json.dumps(doc, indent=2))
PY
