#!/usr/bin/env bash
# Throughput and peak memory of `chambercal ingest` on a simulated 1 kHz log
# of about 1 GB (page cache warm), against `wc -l` and pandas.read_csv
# (Debian's python3-pandas, bench/pandas_read.py) merely reading the same
# file, plus the same log gzip-compressed. Prints a markdown table.
#
#   ingest/bench/bench_ingest.sh [--bin BUILD/app/chambercal] [--dir /tmp/chambercal_bench_ingest]
#                                [--noise-interval-s 3000] [--x4] [--keep]
#
#   --noise-interval-s S  length of the simulator's static rest before each
#                         tumble; 3000 s gives ~1.0 GB (23 M rows at 1 kHz)
#   --x4                  also measure a log four times larger (~4 GB; needs
#                         ~5 GB in --dir), ingest 2 threads only
#   --keep                keep the generated logs (deleted by default)
#
# Every figure of the table comes from this one run. Wall times are the
# median of REPEAT (5) runs, taken from the clock in nanoseconds; peak memory
# is /usr/bin/time's maximum resident set size of the whole process. The
# ratios to `wc -l` pair each ingest run with a `wc -l` run just before it
# (the medians of those), so that a slower or faster spell of a shared
# machine moves both sides. The logs are generated, never committed.
set -euo pipefail

root=$(cd "$(dirname "$0")/../.." && pwd)
bin=$root/build-ingest/app/chambercal
dir=/tmp/chambercal_bench_ingest
noise_s=3000
x4=0
keep=0
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin=$2; shift 2 ;;
    --dir) dir=$2; shift 2 ;;
    --noise-interval-s) noise_s=$2; shift 2 ;;
    --x4) x4=1; shift ;;
    --keep) keep=1; shift ;;
    *) echo "bench_ingest.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
repeat=${REPEAT:-5}
python=/usr/bin/python3  # Debian's python3 with python3-pandas
[ -x "$bin" ] || { echo "bench_ingest.sh: no binary $bin (build first)" >&2; exit 1; }
"$python" -c 'import pandas' 2>/dev/null ||
  { echo "bench_ingest.sh: $python has no pandas (scripts/install-deps.sh --bench)" >&2; exit 1; }
mkdir -p "$dir"
out=$dir/plateaus.json
cleanup() {
  rm -f "$out"
  if [ "$keep" = 0 ]; then rm -rf "$dir/x1" "$dir/x4"; fi
}
trap cleanup EXIT

gen() {  # gen FOLDER NOISE_S [--gzip]: simulated 1 kHz sweep (6 plateaus), once
  local d=$1 s=$2
  shift 2
  local f=$d/log.csv
  [ $# -gt 0 ] && f=$d/log.csv.gz
  if [ ! -s "$f" ]; then
    echo "generating $f (noise interval $s s) ..." >&2
    nice -n 10 "$bin" simulate -o "$d" --rate-hz 1000 --noise-interval-s "$s" "$@" >/dev/null 2>&1
  fi
}
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
# run CMD...: prints "wall_s peak_kB cpu_s" of one run (stdout/stderr of CMD
# dropped); cpu = user + system time of the process and its threads. The
# wall time is read from the clock in microseconds (time's %e has 10 ms
# steps), less $overhead: the median time of `run true`, which starts
# /usr/bin/time and a program that does nothing.
overhead=0
run() {
  local tf t0 t1
  tf=$(mktemp)
  t0=$EPOCHREALTIME
  /usr/bin/time -o "$tf" -f '%M %U %S' "$@" >/dev/null 2>&1 ||
    { cat "$tf" >&2; rm -f "$tf"; return 1; }
  t1=$EPOCHREALTIME
  tail -1 "$tf" | awk -v a="$t0" -v b="$t1" -v o="$overhead" \
    '{w = b - a - o; printf "%.4f %s %.2f\n", (w > 0 ? w : 0), $1, $2 + $3}'
  rm -f "$tf"
}
# measure CMD...: median wall and CPU over $repeat runs and the largest peak
# -> "wall_s peak_kB cpu_s"
measure() {
  local walls=() cpus=() peak=0 w k c
  for _ in $(seq "$repeat"); do
    read -r w k c < <(run "$@")
    walls+=("$w")
    cpus+=("$c")
    [ "$k" -gt "$peak" ] && peak=$k
  done
  echo "$(printf '%s\n' "${walls[@]}" | median) $peak $(printf '%s\n' "${cpus[@]}" | median)"
}
# measure_vs_wc FILE CMD...: `wc -l FILE` and CMD in turns, $repeat times
# each -> "wall_s peak_kB cpu_s wc_wall_s" (CMD's as measure, and the median
# wall time of the wc -l runs between)
measure_vs_wc() {
  local file=$1 walls=() cpus=() wcs=() peak=0 w k c
  shift
  for _ in $(seq "$repeat"); do
    read -r w k c < <(run wc -l "$file")
    wcs+=("$w")
    read -r w k c < <(run "$@")
    walls+=("$w")
    cpus+=("$c")
    [ "$k" -gt "$peak" ] && peak=$k
  done
  echo "$(printf '%s\n' "${walls[@]}" | median) $peak $(printf '%s\n' "${cpus[@]}" | median)" \
    "$(printf '%s\n' "${wcs[@]}" | median)"
}
# pandas: the time read_csv itself takes (bench/pandas_read.py reports it);
# CPU and peak memory are of the whole python process (imports included).
pandas_read() {
  local walls=() cpus=() peak=0 w k c tf
  tf=$(mktemp)
  for _ in $(seq "$repeat"); do
    /usr/bin/time -o "$tf.time" -f '%M %U %S' "$python" "$root/bench/pandas_read.py" "$1" >"$tf"
    w=$("$python" -c 'import json,sys; print(json.load(open(sys.argv[1]))["read_csv_s"])' "$tf")
    read -r k c < <(tail -1 "$tf.time" | awk '{printf "%s %.2f\n", $1, $2 + $3}')
    walls+=("$w")
    cpus+=("$c")
    [ "$k" -gt "$peak" ] && peak=$k
  done
  rm -f "$tf" "$tf.time"
  echo "$(printf '%s\n' "${walls[@]}" | median) $peak $(printf '%s\n' "${cpus[@]}" | median)"
}

gen "$dir/x1" "$noise_s"
log=$dir/x1/log.csv
plan=$dir/x1/plan.csv
if [ ! -s "$log.gz" ]; then
  echo "compressing $log.gz ..." >&2
  nice -n 10 gzip -6 -c "$log" >"$log.gz"
fi
size=$(stat -c %s "$log")
rows=$(($(grep -c -v '^#' "$log") - 1))
cat "$log" >/dev/null  # page cache warm

read -r overhead _ _ < <(measure true)
declare -A W P C WC
read -r W[wc] P[wc] C[wc] < <(measure wc -l "$log")
read -r W[pandas] P[pandas] C[pandas] < <(pandas_read "$log")
for t in 1 2; do
  read -r W[ing$t] P[ing$t] C[ing$t] WC[ing$t] < <(measure_vs_wc "$log" \
    "$bin" ingest "$log" --plan "$plan" -o "$out" --threads $t)
done
read -r W[gz] P[gz] C[gz] WC[gz] < <(measure_vs_wc "$log" \
  "$bin" ingest "$log.gz" --plan "$plan" -o "$out" --threads 2)
read -r W[gzcat] P[gzcat] C[gzcat] < <(measure gzip -dc "$log.gz")
read -r W[ver] P[ver] C[ver] < <(measure "$bin" --version)

mb() { awk -v b="$1" 'BEGIN {printf "%.0f", b / 1e6}'; }
row() {  # row LABEL KEY BYTES
  local label=$1 k=$2 bytes=$3
  awk -v l="$label" -v w="${W[$k]}" -v kb="${P[$k]}" -v c="${C[$k]}" -v b="$bytes" \
    -v wc="${WC[$k]:-${W[wc]}}" -v cwc="${C[wc]}" -v pd="${W[pandas]}" \
    -v ing="$([[ $k == ing* || $k == gz ]] && echo 1 || echo 0)" \
    'BEGIN {
       ratio_pd = ing ? sprintf("%.1f", pd / w) : "";
       mbs = b > 0 ? sprintf("%.0f", b / 1e6 / w) : "-";
       xwc = b > 0 ? sprintf("%.2f", w / wc) : "-";
       xcwc = b > 0 && cwc > 0 ? sprintf("%.1f", c / cwc) : "-";
       printf "| %s | %.3f | %s | %s | %s | %.2f | %s | %.1f |\n", l, w, mbs, xwc, ratio_pd, c, xcwc, kb / 1024
     }'
}
echo
echo "log: $log, $(mb "$size") MB, $rows rows at 1 kHz (simulate --noise-interval-s $noise_s);"
echo "gzip copy $(mb "$(stat -c %s "$log.gz")") MB; $(nproc) cores, load average" \
  "$(cut -d' ' -f1-3 /proc/loadavg) at the end; median of $repeat runs; wall times less" \
  "$(awk -v o="$overhead" 'BEGIN {printf "%.1f", o * 1000}') ms of /usr/bin/time start-up"
echo
echo "x wc -l (wall): of the ingest rows, against the wc -l runs paired with them (median" \
  "$(awk -v a="${WC[ing2]}" 'BEGIN {printf "%.3f", a}') s beside --threads 2)"
echo
echo "| command | wall s | MB/s (text) | x wc -l (wall) | pandas / this (wall) | CPU s | x wc -l (CPU) | peak MB |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|"
row 'wc -l' wc "$size"
row 'pandas.read_csv (read only; CPU/peak: whole python)' pandas "$size"
row 'chambercal ingest --threads 1' ing1 "$size"
row 'chambercal ingest --threads 2' ing2 "$size"
row 'chambercal ingest log.csv.gz --threads 2' gz "$size"
row 'gzip -dc log.csv.gz (reference)' gzcat "$size"
row 'chambercal --version (start-up)' ver 0

if [ "$x4" = 1 ]; then
  big_s=$(awk -v s="$noise_s" 'BEGIN {print 4 * s + 2500}')  # 4 x the rows: rests dominate
  gen "$dir/x4" "$big_s"
  log4=$dir/x4/log.csv
  size4=$(stat -c %s "$log4")
  cat "$log4" >/dev/null
  read -r W[x4] P[x4] C[x4] W[wc4] < <(repeat=1 measure_vs_wc "$log4" \
    "$bin" ingest "$log4" --plan "$dir/x4/plan.csv" -o "$out" --threads 2)
  read -r _ P[wc4] C[wc4] < <(repeat=1 measure wc -l "$log4")  # its peak and CPU
  echo
  echo "4x log: $(mb "$size4") MB ($(awk -v a="$size4" -v b="$size" 'BEGIN {printf "%.2f", a / b}')" \
    "x the size), one run each"
  echo
  echo "| command | wall s | MB/s (text) | x wc -l (wall) | CPU s | peak MB |"
  echo "|---|---:|---:|---:|---:|---:|"
  for k in wc4 x4; do
    awk -v l="$([ $k = x4 ] && echo 'chambercal ingest --threads 2' || echo 'wc -l')" \
      -v w="${W[$k]}" -v kb="${P[$k]}" -v c="${C[$k]}" -v b="$size4" -v wc="${W[wc4]}" 'BEGIN {
      printf "| %s | %.3f | %.0f | %.2f | %.2f | %.1f |\n", l, w, b / 1e6 / w, w / wc, c, kb / 1024 }'
  done
fi
