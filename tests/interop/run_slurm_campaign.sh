#!/usr/bin/env bash
# The campaign on a real Slurm: a one-node cluster (munged, slurmctld, slurmd from Debian's
# slurm-wlm and munge) in a temporary folder, run as root in a private network namespace whose
# only interface is loopback, and a private PID namespace (whatever is left when the script ends
# goes with it). It
#   1. runs a small plan (fixtures/campaign/every-factor-2s.json: 26 tasks of 2 s of simulated
#      time) with `precut campaign run --jobs 2`: the reference;
#   2. submits tools/campaign.sbatch for the same plan as a 2-shard array into a shared output
#      folder and checks the results against the reference, byte for byte;
#   3. submits it again into a fresh folder, cancels shard 1 with `scancel` once it has written
#      some of its results, resubmits shard 1 alone, and checks that it resumed (the results
#      written before the cancel are untouched, the rest were run once) and that the final set
#      equals the reference, byte for byte.
# Every wait has a time limit; the daemons are stopped by PID on every exit (trap), and their
# logs are printed when a check fails. Slurm's accounting storage needs slurmdbd and a database:
# it is off here, and the job completion log (jobcomp/filetxt) is the array's accounting.
#
# Usage: tests/interop/run_slurm_campaign.sh [PRECUT_BINARY]
#   PRECUT_BINARY  default: target/debug/precut (built by `cargo build -p precut-host`); a
#                  release binary is ~3x faster
# Needs root (apt-get, the daemons, the namespaces).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
bin="$(cd "$(dirname "${1:-$root/target/debug/precut}")" && pwd)/$(basename "${1:-precut}")"
[ -x "$bin" ] || { echo "precut binary not found at $bin (cargo build -p precut-host)" >&2; exit 2; }

if [ "${PRECUT_SLURM_INSIDE:-}" != 1 ]; then
  [ "$(id -u)" -eq 0 ] || { echo "run as root: it installs packages and starts the Slurm daemons" >&2; exit 2; }
  need=()
  for c in slurmctld slurmd sbatch scancel munged mungekey; do command -v "$c" >/dev/null || need=(slurm-wlm munge); done
  command -v ip >/dev/null || need+=(iproute2)
  if [ ${#need[@]} -gt 0 ]; then
    echo "installing ${need[*]}"
    timeout 300 apt-get update -qq
    DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  fi
  unshare --net --pid --fork --mount-proc true 2>/dev/null || {
    echo "cannot create network and PID namespaces (unshare): the cluster would listen beyond loopback" >&2; exit 1; }
  # --kill-child: if this process is killed (a CI timeout), the script inside gets SIGTERM and
  # its trap stops the daemons.
  exec unshare --net --pid --fork --mount-proc --kill-child=TERM \
    env PRECUT_SLURM_INSIDE=1 bash "${BASH_SOURCE[0]}" "$bin"
fi

# --- inside the namespaces: loopback only, this script is PID 1 -------------------------------
ip link set lo up
# glibc's getaddrinfo(AF_INET, AI_ADDRCONFIG), which Slurm uses, finds no name while 127.0.0.1
# is the only IPv4 address: a second loopback address makes localhost resolve.
ip addr add 127.0.0.2/8 dev lo
start_s=$SECONDS
work="$(mktemp -d /tmp/precut-slurm.XXXXXX)"
chmod 755 "$work" # munged wants every directory above its socket searchable by all
mkdir -p "$work/state" "$work/spool" "$work/logs"
munged_pid="" ctld_pid="" slurmd_pid="" jobs_submitted=() failed=1

# Waits for `squeue -j JOBS` to be empty, at most $2 s.
wait_jobs() { # "jobid[,jobid]" limit_s
  local t0=$SECONDS
  while [ -n "$(squeue -h -j "$1" -o %i 2>/dev/null)" ]; do
    if [ $((SECONDS - t0)) -ge "$2" ]; then echo "FAIL: job(s) $1 still queued or running after $2 s" >&2; squeue >&2 || true; return 1; fi
    sleep 0.5
  done
}

stop_pid() { # pid name
  [ -n "$1" ] && kill -0 "$1" 2>/dev/null || return 0
  kill -TERM "$1" 2>/dev/null || true
  for _ in $(seq 50); do kill -0 "$1" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$1" 2>/dev/null; then echo "$2 (pid $1) did not stop on SIGTERM: SIGKILL" >&2; kill -KILL "$1" 2>/dev/null || true; fi
  wait "$1" 2>/dev/null || true
}

accounting() {
  echo "--- accounting: sacct"
  sacct -j "$(IFS=,; echo "${jobs_submitted[*]}")" 2>&1 | head -n 20 || true
  echo "--- accounting: the job completion log (jobcomp/filetxt, $work/jobcomp.txt)"
  cat "$work/jobcomp.txt" 2>/dev/null || echo "(none)"
}

cleanup() {
  local rc=$?
  trap - EXIT TERM INT
  if [ ${#jobs_submitted[@]} -gt 0 ] && [ -n "$ctld_pid" ] && kill -0 "$ctld_pid" 2>/dev/null; then
    scancel "${jobs_submitted[@]}" 2>/dev/null || true
    wait_jobs "$(IFS=,; echo "${jobs_submitted[*]}")" 20 || true
  fi
  if [ $failed -ne 0 ]; then
    accounting >&2
    for f in slurmctld.log slurmctld.out slurmd.log slurmd.out munged.log; do
      echo "--- $f (last 60 lines)" >&2; tail -n 60 "$work/$f" >&2 2>/dev/null || true
    done
    for f in "$work"/logs/*.log; do
      [ -e "$f" ] || continue; echo "--- job output $(basename "$f")" >&2; tail -n 30 "$f" >&2
    done
  fi
  stop_pid "$slurmd_pid" slurmd
  stop_pid "$ctld_pid" slurmctld
  stop_pid "$munged_pid" munged
  rm -rf "$work"
  [ $failed -eq 0 ] && [ $rc -eq 0 ] && exit 0
  [ $rc -ne 0 ] && exit $rc
  exit 1
}
trap cleanup EXIT
trap 'echo "terminated" >&2; exit 143' TERM INT

fail() { echo "FAIL: $*" >&2; exit 1; }

# --- the plan and the reference ------------------------------------------------------------------
timeout 30 "$bin" campaign plan --perturb "$root/fixtures/campaign/every-factor-2s.json" --out "$work/plan.jsonl" >/dev/null
n=$(wc -l <"$work/plan.jsonl")
[ "$n" -ge 8 ] || fail "the plan has only $n tasks"
t0=$SECONDS
timeout -k 5 300 "$bin" campaign run --plan "$work/plan.jsonl" --out "$work/ref" --jobs 2 >/dev/null
[ "$(ls "$work/ref/results" | wc -l)" -eq "$n" ] || fail "--jobs 2 wrote $(ls "$work/ref/results" | wc -l) of $n results"
echo "ok: the reference, precut campaign run --jobs 2: $n results in $((SECONDS - t0)) s"

# --- the cluster ---------------------------------------------------------------------------------
# Each daemon in its own session (setsid execs it: $! is its PID), so that a signal to this
# script's process group (a CI timeout) reaches the script, whose trap stops them in order.
if command -v mungekey >/dev/null; then
  mungekey --create --keyfile="$work/munge.key"
else
  dd if=/dev/urandom of="$work/munge.key" bs=1024 count=1 status=none
fi
chmod 600 "$work/munge.key"
setsid munged --foreground --key-file="$work/munge.key" --socket="$work/munge.socket" \
  --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munged.seed" \
  >>"$work/munged.log" 2>&1 &
munged_pid=$!
for _ in $(seq 100); do [ -S "$work/munge.socket" ] && break; sleep 0.1; done
[ -S "$work/munge.socket" ] || fail "munged did not create its socket"

# The node as slurmd sees it (its real CPUs and memory).
hw="$(slurmd -C | head -n 1)"
cpus="$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<<"$hw")"
mem="$(sed -n 's/.* RealMemory=\([0-9]*\).*/\1/p' <<<"$hw")"
[ -n "$cpus" ] && [ -n "$mem" ] || fail "cannot read CPUs/RealMemory from: slurmd -C: $hw"
export SLURM_CONF="$work/slurm.conf"
cat >"$SLURM_CONF" <<EOF
# A one-node cluster on loopback (tests/interop/run_slurm_campaign.sh).
ClusterName=precut-ci
SlurmctldHost=localhost(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge.socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
SwitchType=switch/none
MailProg=/bin/true
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/filetxt
JobCompLoc=$work/jobcomp.txt
ReturnToService=2
# A cancelled job's processes get SIGTERM, then SIGKILL this many seconds later.
KillWait=30
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
setsid slurmctld -D -i >"$work/slurmctld.out" 2>&1 &
ctld_pid=$!
setsid slurmd -D -N localhost >"$work/slurmd.out" 2>&1 &
slurmd_pid=$!
t0=$SECONDS
until [ "$(sinfo -h -n localhost -o %t 2>/dev/null)" = idle ]; do
  [ $((SECONDS - t0)) -lt 60 ] || fail "the node is not idle after 60 s: $(sinfo -h -o '%t %E' 2>&1)"
  kill -0 "$ctld_pid" 2>/dev/null || fail "slurmctld exited"
  kill -0 "$slurmd_pid" 2>/dev/null || fail "slurmd exited"
  sleep 0.5
done
echo "ok: a one-node cluster ($cpus CPUs, $mem MB) up in $((SECONDS - t0)) s: slurmctld pid $ctld_pid, slurmd pid $slurmd_pid, munged pid $munged_pid"

# sbatch with the sbatch file's own options, except what a 2-CPU node needs (one CPU and a
# little memory per shard, so that both shards run at once) and the log folder.
submit() { # out_dir array [extra sbatch args...]
  local out="$1" array="$2"; shift 2
  sbatch --parsable --array="$array" --cpus-per-task=1 --mem=512M --time=00:10:00 \
    --output="$work/logs/%A_%a.log" --chdir="$work/logs" \
    --export="ALL,PLAN=$work/plan.jsonl,OUT=$out,PRECUT=$bin,SHARDS=2" "$@" \
    "$root/tools/campaign.sbatch"
}
# The state of one array task, from the job completion log ("" while it has none).
comp_state() { # array_job_id task_id
  awk -v j="ArrayJobId=$1" -v t="ArrayTaskId=$2" '
    { a = 0; b = 0; s = ""
      for (k = 1; k <= NF; k++) { a = a || $k == j; b = b || $k == t; if ($k ~ /^JobState=/) s = substr($k, 10) }
      if (a && b) last = s }
    END { print last }' "$work/jobcomp.txt" 2>/dev/null || true
}
# The same once the job has left the queue: waits (at most 15 s) for its completion record.
final_state() { # array_job_id task_id
  local t0=$SECONDS s=""
  while s="$(comp_state "$1" "$2")"; [ -z "$s" ] && [ $((SECONDS - t0)) -lt 15 ]; do sleep 0.2; done
  echo "${s:-(no completion record)}"
}
same_as_ref() { # dir what
  if diff -r "$work/ref/results" "$1/results" >/dev/null && cmp -s "$work/ref/plan.jsonl" "$1/plan.jsonl"; then
    echo "ok: $2: the same $n results as --jobs 2, byte for byte"
  else
    diff -r "$work/ref/results" "$1/results" | head -n 5 >&2 || true
    fail "$2 differs from --jobs 2"
  fi
}

# --- the array -----------------------------------------------------------------------------------
t0=$SECONDS
job="$(submit "$work/out" 0-1)"
jobs_submitted+=("$job")
wait_jobs "$job" 240
for i in 0 1; do
  s="$(final_state "$job" "$i")"
  [ "$s" = COMPLETED ] || fail "array task ${job}_$i ended $s, not COMPLETED"
done
echo "ok: array job $job (2 shards) completed in $((SECONDS - t0)) s"
same_as_ref "$work/out" "the Slurm array"

# --- preemption: cancel shard 1 midway, resubmit it ----------------------------------------------
t0=$SECONDS
job="$(submit "$work/pre" 0-1)"
jobs_submitted+=("$job")
# Shard 1 is every second task from the second one (--shard 1/2).
mapfile -t ids1 < <(awk 'NR % 2 == 0' "$work/plan.jsonl" | sed -n 's/^{"id":"\([^"]*\)".*/\1/p')
[ ${#ids1[@]} -eq $((n / 2)) ] || fail "cannot read the ids of shard 1 from the plan"
done1() { local k=0 id; for id in "${ids1[@]}"; do [ -e "$work/pre/results/$id.json" ] && k=$((k + 1)); done; echo $k; }
until [ "$(done1)" -ge 2 ]; do
  [ $((SECONDS - t0)) -lt 180 ] || fail "shard 1 wrote no 2 results in 180 s"
  [ -n "$(squeue -h -j "${job}_1" -o %i 2>/dev/null)" ] || fail "shard 1 ended before it could be cancelled"
  sleep 0.1
done
scancel "${job}_1"
wait_jobs "${job}_1" 60
k="$(done1)"
s="$(final_state "$job" 1)"
[ "$s" = CANCELLED ] || fail "the cancelled shard ended $s"
[ "$k" -lt ${#ids1[@]} ] || fail "shard 1 finished all its ${#ids1[@]} tasks before the cancel took effect"
log1="$work/logs/${job}_1.log"
grep -q '"interrupted": true' "$log1" || fail "precut did not report an interrupted run in $log1"
# The task that was running got the same SIGTERM: not recorded as a crash, it runs again.
grep -q '"crashed": 0,' "$log1" || fail "the cancelled shard recorded a crash: $(cat "$log1")"
left="$(for id in "${ids1[@]}"; do ls "$work/pre/tmp" | grep -F "$id." || true; done)"
[ -z "$left" ] || fail "the cancelled shard left files in tmp/: $left"
echo "ok: shard ${job}_1 cancelled with $k of its ${#ids1[@]} results written; precut stopped on SIGTERM and left no partial file"
# What existed before the resubmission (shard 1's results and those shard 0 has written so far,
# it still runs): inode, modification time and hash of each result file.
snap() { (cd "$work/pre/results" && for f in *.json; do printf '%s %s\n' "$(stat -c '%i %y' "$f")" "$(sha256sum "$f")"; done); }
snap >"$work/before.txt"
before=$(wc -l <"$work/before.txt")

re="$(submit "$work/pre" 1)"
jobs_submitted+=("$re")
wait_jobs "$job,$re" 240
s="$(final_state "$job" 0)"
[ "$s" = COMPLETED ] || fail "shard 0 of $job ended $s"
s="$(final_state "$re" 1)"
[ "$s" = COMPLETED ] || fail "the resubmitted shard ${re}_1 ended $s"
log2="$work/logs/${re}_1.log"
grep -q "\"already_done\": $k," "$log2" && grep -q "\"ran\": $(( ${#ids1[@]} - k ))," "$log2" \
  || { cat "$log2" >&2; fail "the resubmitted shard did not resume from $k done tasks"; }
# Every result present before the resubmission is the same file, unrewritten: nothing ran twice.
kept=$(snap | grep -c -F -x -f "$work/before.txt" || true)
[ "$kept" -eq "$before" ] \
  || { snap | diff "$work/before.txt" - | head -n 5 >&2; fail "results written before the resubmission were rewritten"; }
echo "ok: the resubmitted shard ${re}_1 skipped the $k done tasks and ran the other $(( ${#ids1[@]} - k )); the $before result files present before it (both shards) are untouched"
same_as_ref "$work/pre" "the preempted and resubmitted array"

accounting
failed=0
echo "slurm campaign: all checks passed in $((SECONDS - start_s)) s"
