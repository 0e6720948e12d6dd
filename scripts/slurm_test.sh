#!/usr/bin/env bash
# The two cluster recipes of examples/README.md on a real Slurm: starts a
# one-node cluster on this machine from Debian's packages (munged,
# slurmctld, slurmd, each with its own key, socket, ports, state, spool and
# log folders under a temporary folder), simulates three units and runs
# examples/batch/Makefile three times: with a plain `make -j2`; inside one
# allocation (salloc) with every recipe line an `srun` job step; and as a
# job array, one task per unit, with the summary as a job after them
# (afterok). Each Slurm run's outputs must equal the plain run's byte for
# byte. The daemons are stopped by their pid files at the end, also when a
# step fails.
#
#   scripts/slurm_test.sh [CHAMBERCAL]       (make test-slurm; needs root)
#
# CHAMBERCAL is the binary (default build/app/chambercal). Missing packages
# (slurm-wlm, munge) are installed first (scripts/install-deps.sh --slurm).
# KEEP=1 keeps the temporary folder (logs, outputs) and prints its path.
set -euo pipefail

src=$(cd "$(dirname "$0")/.." && pwd -P)
bin=$(realpath "${1:-$src/build/app/chambercal}")
[ -x "$bin" ] || { echo "slurm_test: no binary at $bin (build it first)" >&2; exit 2; }
[ "$(id -u)" -eq 0 ] || { echo "slurm_test: run as root (SlurmUser=root, munged)" >&2; exit 2; }
"$src/scripts/install-deps.sh" --slurm

tmp=$(mktemp -d "${TMPDIR:-/tmp}/chambercal-slurm.XXXXXX")
tmp=$(cd "$tmp" && pwd -P)
# The Slurm and munge folders must be reachable by the daemons (root) only.
chmod 700 "$tmp"
mkdir -p "$tmp"/{munge,state,spool,log,logs}
host=$(hostname -s)

stop_daemons() {
  local name pid
  # Jobs still running (a failed or interrupted run) first: slurmd's exit
  # would leave their steps running.
  if [ -f "$tmp/slurmctld.pid" ] && [ -n "$(squeue -h -o %i 2>/dev/null)" ]; then
    scancel --full --quiet --user=root 2>/dev/null || true
    for _ in $(seq 100); do [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break; sleep 0.1; done
  fi
  for name in slurmd slurmctld munged; do
    [ -f "$tmp/$name.pid" ] || continue
    pid=$(cat "$tmp/$name.pid")
    if kill "$pid" 2>/dev/null; then
      # Up to 10 s for a clean exit.
      for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
  done
}
finish() {
  local rc=$?
  stop_daemons
  if [ "$rc" -ne 0 ]; then
    echo "slurm_test: FAIL (exit $rc); daemon logs:" >&2
    tail -n 20 "$tmp"/log/*.log >&2 2>/dev/null || true
  fi
  if [ "${KEEP:-0}" = 1 ]; then echo "slurm_test: kept $tmp" >&2; else rm -rf "$tmp"; fi
}
trap finish EXIT
trap 'exit 130' INT TERM

# Two free TCP ports for slurmctld and slurmd, from a range Slurm's own
# defaults (6817, 6818) stay clear of.
free_port() {
  local p
  for p in $(seq "$1" "$(($1 + 200))"); do
    if ! ss -Htln "sport = :$p" | grep -q .; then echo "$p"; return; fi
  done
  echo "slurm_test: no free port from $1" >&2
  exit 1
}
ctld_port=$(free_port 17817)
slurmd_port=$(free_port $((ctld_port + 1)))

echo "== munged (own key and socket)"
dd if=/dev/urandom of="$tmp/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge/munge.key"
socket=$tmp/munge/munge.socket
munged --force --key-file="$tmp/munge/munge.key" --socket="$socket" \
  --pid-file="$tmp/munged.pid" --log-file="$tmp/log/munged.log" --seed-file="$tmp/munge/seed"
munge --socket="$socket" -n | unmunge --socket="$socket" >/dev/null

echo "== slurmctld, slurmd ($host, ports $ctld_port $slurmd_port)"
export SLURM_CONF=$tmp/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=chambercal-test
MailProg=/bin/true
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
ProctrackType=proctrack/pgid
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
# The node as configured, whatever this machine has.
SlurmdParameters=config_overrides
NodeName=$host CPUs=2 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -c -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 120); do
  state=$(sinfo -h -n "$host" -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.5
done
[ "$state" = idle ] || { echo "slurm_test: node state '$state', not idle" >&2; exit 1; }
sinfo

echo "== three simulated units"
# The sweep of examples/batch/batch_makefile_test.cc, one seed per unit.
for i in 1 2 3; do
  "$bin" simulate --seed $((10 + i)) --unit "IMU-00$i" --plateaus=-10,20,50 --hold-s 1.5 \
    --noise-interval-s 10 --dwell-after-s 2 --ramp-c-per-min 30 --sensor-lag-s 10 \
    --self-heating-tau-s 10 --min-soak-s 10 --settle-c-per-min 0.2 --gzip \
    -o "$tmp/sim-$i" >/dev/null
  cp "$tmp/sim-$i/log.csv.gz" "$tmp/logs/IMU-00$i.csv.gz"
done
cp "$tmp/sim-1/plan.csv" "$tmp/logs/plan.csv"

# Every run uses OUT=out from a folder of its own, so that any path an
# output records is the same text in all. The Make that runs this script
# (make test-slurm) must not pass its job server to them, nor through sbatch,
# which exports the environment to the jobs.
unset MAKEFLAGS MFLAGS MAKELEVEL
# The binary by name, from PATH (which srun and sbatch pass on to the jobs),
# as in the README's recipes.
PATH=$(dirname "$bin"):$PATH
[ "$(command -v chambercal)" = "$bin" ] || { echo "slurm_test: chambercal on PATH is not $bin" >&2; exit 1; }
batch="make -f $src/examples/batch/Makefile LOGS=../logs OUT=out CHAMBERCAL=chambercal"
batch+=" FLEET_PROFILE=adxl345_itg3200"
mkdir -p "$tmp/plain" "$tmp/salloc" "$tmp/array"
seconds_since() { awk "BEGIN { printf \"%.1f\", $EPOCHREALTIME - $1 }"; }
# Job steps slurmd has launched so far ("launch task StepId=<job>.<step>").
steps_launched() { grep -c 'launch task StepId=' "$tmp/log/slurmd.log" || true; }

echo "== plain make -j2"
start=$EPOCHREALTIME
(cd "$tmp/plain" && $batch -j2 >"$tmp/plain.log" 2>&1) || { cat "$tmp/plain.log" >&2; exit 1; }
plain_s=$(seconds_since "$start")

echo "== one allocation: make -j2 inside salloc, every recipe line an srun step"
start=$EPOCHREALTIME
(cd "$tmp/salloc" && salloc --ntasks=2 --cpus-per-task=1 --quiet \
  $batch -j2 SHELL=srun .SHELLFLAGS='--ntasks=1 --nodes=1 --exact --quiet /bin/sh -c' \
  >"$tmp/salloc.log" 2>&1) || { cat "$tmp/salloc.log" >&2; exit 1; }
salloc_s=$(seconds_since "$start")
cat "$tmp/salloc.log"
recipes=$(grep -c '^mkdir\|^chambercal' "$tmp/salloc.log" || true)
steps=$(steps_launched)
grep 'launch task StepId=' "$tmp/log/slurmd.log" | sed -n '1,3p;$p'
echo "recipe lines: $recipes; job steps slurmd launched: $steps"
[ "$steps" -eq "$recipes" ] && [ "$recipes" -gt 0 ] ||
  { echo "slurm_test: $steps job steps for $recipes recipe lines" >&2; exit 1; }

echo "== job array: one task per unit, then the summary (afterok)"
start=$EPOCHREALTIME
# (set -e does not hold inside a subshell followed by ||: each step checks.)
(
  cd "$tmp/array" || exit 1
  n=$($batch -s list | wc -w)
  jid=$(sbatch --parsable --array=0-$((n - 1))%200 --ntasks=1 --wrap \
    "set -- \$($batch -s list); shift \$SLURM_ARRAY_TASK_ID; $batch out/\$1/report/index.html") ||
    exit 1
  echo "array job $jid, $n tasks"
  # --wait: returns when the summary job ends, with its exit code; a failed
  # task cancels it (its dependency can no longer be met).
  summary=$(sbatch --parsable --wait --kill-on-invalid-dep=yes --dependency=afterok:"$jid" \
    --ntasks=1 --wrap "$batch") || exit 1
  echo "summary job $summary"
) >"$tmp/array.log" 2>&1 || { cat "$tmp/array.log" "$tmp"/array/slurm-*.out >&2; exit 1; }
array_s=$(seconds_since "$start")
cat "$tmp/array.log"
for f in "$tmp"/array/slurm-*.out; do
  echo "-- ${f##*/}"
  cat "$f"
done
# The summary job found every unit up to date: its only recipe is fleet's.
summary_out=$tmp/array/slurm-$(sed -n 's/^summary job //p' "$tmp/array.log").out
[ "$(grep -c '^chambercal' "$summary_out")" -eq 1 ] && grep -q '^chambercal fleet' "$summary_out" ||
  { echo "slurm_test: the summary job did not run fleet alone ($summary_out)" >&2; exit 1; }

echo "== compare with the plain run"
(cd "$tmp/plain/out" && find . -type f | sort) >"$tmp/plain.files"
[ "$(grep -c '^\./IMU-00[123]/report/index.html$' "$tmp/plain.files")" -eq 3 ] &&
  grep -q '^\./fleet/index.html$' "$tmp/plain.files" ||
  { echo "slurm_test: the plain run did not build 3 units and the summary" >&2; exit 1; }
for run in salloc array; do
  (cd "$tmp/$run/out" && find . -type f | sort) >"$tmp/$run.files"
  diff "$tmp/plain.files" "$tmp/$run.files" >&2 ||
    { echo "slurm_test: $run: other files than the plain run" >&2; exit 1; }
  while read -r f; do
    cmp "$tmp/plain/out/$f" "$tmp/$run/out/$f" >&2 || { echo "slurm_test: $run: $f differs" >&2; exit 1; }
  done <"$tmp/plain.files"
done
printf 'slurm_test: ok: %d files (3 units, fleet summary) byte-identical in all three runs;' \
  "$(wc -l <"$tmp/plain.files")"
printf ' plain make -j2 %s s, one allocation %s s, job array %s s\n' "$plain_s" "$salloc_s" "$array_s"
