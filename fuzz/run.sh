#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, `cmake --preset fuzz` into build-fuzz/)
# and runs each for SECONDS.
#
#   fuzz/run.sh SECONDS [TARGET...]      default: every target, one after another
#   FUZZ_PARALLEL=2 fuzz/run.sh 600      two targets at a time
#   FUZZ_CMAKE_ARGS="-D..." fuzz/run.sh 60   extra arguments for the configure step
#
# Each target starts from its seed corpus fuzz/corpus/<target>/ (kept small in
# git) plus the inputs earlier runs found (build-fuzz/fuzz-corpus/<target>/);
# crashes go to build-fuzz/fuzz-artifacts/<target>/ and the script exits 1 if
# any target found one; build-fuzz/fuzz-logs/summary.txt collects the final
# statistics line of each run. Reproduce a finding with
#   build-fuzz/fuzz/<target> build-fuzz/fuzz-artifacts/<target>/crash-...
# Runs under `nice`, one fuzzing process per target (-jobs=1): the machine is
# shared.
set -euo pipefail

if [[ $# -lt 1 || ! "$1" =~ ^[0-9]+$ ]]; then
  echo "usage: fuzz/run.sh SECONDS [TARGET...]" >&2
  exit 2
fi
seconds=$1
shift
root="$(cd "$(dirname "$0")/.." && pwd)"
build="$root/build-fuzz"
parallel="${FUZZ_PARALLEL:-1}"

# shellcheck disable=SC2086
cmake --preset fuzz -S "$root" ${FUZZ_CMAKE_ARGS:-} >/dev/null
cmake --build "$build" --target chambercal_fuzzers -j2

if [[ $# -gt 0 ]]; then
  targets=("$@")
else
  targets=()
  for dir in "$root"/fuzz/corpus/*/; do
    t="$(basename "$dir")"
    [[ -x "$build/fuzz/$t" ]] && targets+=("$t")
  done
fi

run_one() {
  local t=$1
  local corpus="$build/fuzz-corpus/$t" artifacts="$build/fuzz-artifacts/$t"
  local log="$build/fuzz-logs/$t.log"
  mkdir -p "$corpus" "$artifacts" "$(dirname "$log")"
  local opts=(-max_total_time="$seconds" -print_final_stats=1 -artifact_prefix="$artifacts/"
              -timeout=20 -rss_limit_mb=2048)
  [[ -f "$root/fuzz/$t.options" ]] && read -r -a extra <"$root/fuzz/$t.options" && opts+=("${extra[@]}")
  [[ -f "$root/fuzz/dict/$t.dict" ]] && opts+=(-dict="$root/fuzz/dict/$t.dict")
  local rc=0
  nice -n 10 "$build/fuzz/$t" "${opts[@]}" "$corpus" "$root/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  # libFuzzer's final statistics: executions, executions per second, and the
  # corpus size and edge coverage of its last status line.
  local execs rate cov corp secs
  execs=$(grep -ao 'stat::number_of_executed_units: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  rate=$(grep -ao 'stat::average_exec_per_sec: *[0-9]*' "$log" | tail -1 | awk '{print $2}')
  cov=$(grep -ao 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  corp=$(grep -ao 'corp: [0-9]*/[0-9]*[a-zA-Z]*' "$log" | tail -1 | awk '{print $2}')
  secs=$(grep -ao 'Done [0-9]* runs in [0-9]* second' "$log" | tail -1 | awk '{print $5}')
  local stats="${execs:-?} executions in ${secs:-?} s (${rate:-?}/s), corpus ${corp:-?}, coverage ${cov:-?} edges"
  if [[ $rc -eq 0 ]]; then
    echo "$t: $stats, no finding" | tee -a "$build/fuzz-logs/summary.txt"
  else
    echo "$t: FINDING after ${execs:-?} executions (exit $rc), see $log and $artifacts/" |
      tee -a "$build/fuzz-logs/summary.txt"
    grep -a -m3 -E 'ERROR|INVARIANT|runtime error|uncaught' "$log" | sed 's/^/    /' || true
  fi
  return $rc
}

status=0
pids=()
for t in "${targets[@]}"; do
  if [[ ! -x "$build/fuzz/$t" ]]; then
    echo "$t: not built" >&2
    status=1
    continue
  fi
  run_one "$t" &
  pids+=($!)
  if [[ ${#pids[@]} -ge $parallel ]]; then
    wait "${pids[0]}" || status=1
    pids=("${pids[@]:1}")
  fi
done
for p in "${pids[@]}"; do wait "$p" || status=1; done
exit $status
