#!/usr/bin/env bash
# Executor equivalence on the real simulator: one small campaign plan (26 tasks of 2 s of
# simulated time, every perturbation factor, plus one task whose scene does not exist and which
# therefore crashes) run with `precut campaign run --jobs 1`, `--jobs 2`, as two shards, and
# with tools/campaign_ray.py on a local 2-CPU Ray cluster (no dashboard, loopback); asserts that
# the result files are identical byte for byte, the crash recorded with the same reason. Every
# process has a hard time limit and is ended by PID.
#
# Usage: tests/interop/run_ray_campaign.sh [PRECUT_BINARY]
#   PRECUT_BINARY  default: target/debug/precut (built by `cargo build -p precut-host`); a
#                  release binary is ~3x faster
# Environment:
#   RAY_VENV   virtual environment to create/use (default: /tmp/precut-venv-ray)
#   PYTHON     interpreter for the venv (default: python3.11, else python3)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
bin="$(cd "$(dirname "${1:-$root/target/debug/precut}")" && pwd)/$(basename "${1:-precut}")"
venv="${RAY_VENV:-/tmp/precut-venv-ray}"
py="${PYTHON:-$(command -v python3.11 || command -v python3)}"
[ -x "$bin" ] || { echo "precut binary not found at $bin (cargo build -p precut-host)" >&2; exit 2; }

if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import ray" 2>/dev/null; then
  echo "creating $venv and installing ray"
  timeout 300 "$py" -m venv "$venv"
  timeout 900 "$venv/bin/pip" install --quiet "ray==2.*"
fi

work="$(mktemp -d)"
ray_pid=""
cleanup() {
  if [ -n "$ray_pid" ] && kill -0 "$ray_pid" 2>/dev/null; then
    kill "$ray_pid" 2>/dev/null || true
    wait "$ray_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT

# The real-simulator plan, shared with host-driver/tests/campaign_cli.rs (PERTURB_REAL).
cp "$root/fixtures/campaign/every-factor-2s.json" "$work/perturb.json"
timeout 30 "$bin" campaign plan --perturb "$work/perturb.json" --out "$work/plan.jsonl" >/dev/null
# One more task, on a scene that is not built in: the simulator refuses it (exit 2), and every
# executor must record it as crashed with the same bytes.
crash="999999-no-such-scene-s1"
head -n 1 "$work/plan.jsonl" | "$py" -c '
import json, sys
t = json.load(sys.stdin)
t["id"], t["scene"] = sys.argv[1], "no-such-scene"
print(json.dumps(t, separators=(",", ":")))' "$crash" >>"$work/plan.jsonl"
n=$(wc -l <"$work/plan.jsonl")
[ "$n" -ge 25 ] || { echo "plan has only $n tasks" >&2; exit 1; }
fake=()

fails=0
check() { # name dir
  if diff -r "$work/j1/results" "$2/results" >/dev/null && cmp -s "$work/j1/plan.jsonl" "$2/plan.jsonl"; then
    echo "ok: $1 gives the same $n results as --jobs 1"
  else
    echo "FAIL: $1 differs from --jobs 1" >&2; diff -r "$work/j1/results" "$2/results" | head -5 >&2 || true
    fails=$((fails + 1))
  fi
}

timeout -k 5 900 "$bin" campaign run --plan "$work/plan.jsonl" --out "$work/j1" --jobs 1 ${fake[@]+"${fake[@]}"} >/dev/null
[ "$(ls "$work/j1/results" | wc -l)" -eq "$n" ] || { echo "FAIL: --jobs 1 wrote $(ls "$work/j1/results" | wc -l) of $n" >&2; exit 1; }
grep -q '"reason":"crashed: exit code 2"' "$work/j1/results/$crash.json" || { echo "FAIL: the crash is not recorded" >&2; exit 1; }
[ "$(grep -l '"crashed":true' "$work/j1/results/"*.json | wc -l)" -eq 1 ] || { echo "FAIL: a simulated task crashed" >&2; exit 1; }
echo "ok: --jobs 1 ran $((n - 1)) simulated tasks and recorded the crashing one with its reason"

timeout -k 5 900 "$bin" campaign run --plan "$work/plan.jsonl" --out "$work/j2" --jobs 2 ${fake[@]+"${fake[@]}"} >/dev/null
check "--jobs 2" "$work/j2"
for i in 0 1; do
  timeout -k 5 900 "$bin" campaign run --plan "$work/plan.jsonl" --out "$work/sh" --jobs 1 --shard "$i/2" ${fake[@]+"${fake[@]}"} >/dev/null
done
check "two shards" "$work/sh"

pargs=()
for x in ${fake[@]+"${fake[@]}"}; do pargs+=("--precut-arg=$x"); done
set +e
timeout -k 10 600 "$venv/bin/python" "$root/tools/campaign_ray.py" --plan "$work/plan.jsonl" \
  --out "$work/ray" --precut "$bin" --num-cpus 2 ${pargs[@]+"${pargs[@]}"} >"$work/ray.out" 2>"$work/ray.err" &
ray_pid=$!
wait "$ray_pid"; rc=$?
ray_pid=""
set -e
if [ $rc -ne 0 ]; then
  echo "FAIL: campaign_ray.py exit $rc" >&2; tail -n 30 "$work/ray.err" >&2; fails=$((fails + 1))
else
  check "Ray (local 2-CPU cluster)" "$work/ray"
fi
echo "ray campaign: $((4 - fails)) passed, $fails failed"
[ $fails -eq 0 ]
