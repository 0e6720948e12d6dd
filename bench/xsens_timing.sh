#!/usr/bin/env bash
# Wall time of the whole reference-free calibration of the Xsens log of
# imu_tk (shared/datasets/imu_tk_xsens): `chambercal ingest --layout imu_tk`
# then `chambercal fit --mode reference-free`, two processes as a user runs
# them, REPEAT (9) times after one warm-up run. Prints the median and the
# range of the two together and of each stage, the machine's load average
# before and after (a shared machine's other work moves the figures), and
# the calibrated gravity-norm residual of the last run.
#
#   bench/xsens_timing.sh [--bin build/app/chambercal] [--data ../shared/datasets/imu_tk_xsens]
#                         [--repeat 9]
#
# imu_tk itself is not run here (it is not packaged for Debian); compare the
# median with imu_tk's time measured on the same machine type.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/build/app/chambercal
data=$root/../shared/datasets/imu_tk_xsens
repeat=9
while [ $# -gt 0 ]; do
  case $1 in
    --bin) bin=$2; shift 2 ;;
    --data) data=$2; shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    *) echo "usage: $0 [--bin PATH] [--data DIR] [--repeat N]" >&2; exit 2 ;;
  esac
done
if [ ! -f "$data/xsens_acc.mat" ]; then
  echo "$0: no Xsens log at $data (pass --data DIR)" >&2
  exit 2
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Nanosecond clock around one command; prints the seconds.
timed() {
  local t0 t1
  t0=$(date +%s%N)
  "$@" >/dev/null 2>"$work/err" || { cat "$work/err" >&2; exit 1; }
  t1=$(date +%s%N)
  echo "$(( (t1 - t0) / 1000 ))e-6"
}

run_once() {
  local a b
  a=$(timed "$bin" ingest --layout imu_tk --accel "$data/xsens_acc.mat" \
        --gyro "$data/xsens_gyro.mat" --profile xsens_mti --gravity 9.81744 -o "$work/p.json")
  b=$(timed "$bin" fit --mode reference-free --split all "$work/p.json" -o "$work/f.json")
  echo "$a $b"
}

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
run_once >/dev/null  # warm-up: page cache, dynamic loader
for _ in $(seq "$repeat"); do run_once; done >"$work/times"
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

python3 - "$work/times" "$load_before" "$load_after" "$work/f.json" <<'PY'
import json, statistics, sys
rows = [tuple(map(float, l.split())) for l in open(sys.argv[1])]
cols = {"ingest": [r[0] for r in rows], "fit": [r[1] for r in rows],
        "ingest + fit": [r[0] + r[1] for r in rows]}
print(f"Xsens log, reference-free, {len(rows)} runs (load average before {sys.argv[2]}, "
      f"after {sys.argv[3]})")
print("| stage | median [ms] | min [ms] | max [ms] |")
print("|---|---|---|---|")
for name, v in cols.items():
    print(f"| {name} | {1e3 * statistics.median(v):.1f} | {1e3 * min(v):.1f} | {1e3 * max(v):.1f} |")
fit = json.load(open(sys.argv[4]))
acc = fit["plateaus"][0]["accel"]
print(f"gravity-norm residual over the static intervals: {acc['rms_train']:.4f} mg "
      f"(before calibration {acc['rms_raw_train']:.2f} mg)")
PY
