#!/usr/bin/env bash
# Wall time and peak memory of `chambercal ingest` against `wc -l` on the same
# large log (page cache warm), plain and gzip.
#
#   ingest/bench/compare_wc.sh BUILD_DIR [SIZE_MB=400] [LOG=/tmp/chambercal_ingest_bench.csv]
#
# The log is generated (once) by BUILD_DIR/ingest/ingest_benchmark's generator;
# it is not part of the repository. Each command runs REPEAT (3) times; the
# median wall time is reported.
set -euo pipefail
build=${1:?usage: compare_wc.sh BUILD_DIR [SIZE_MB] [LOG]}
mb=${2:-400}
log=${3:-/tmp/chambercal_ingest_bench.csv}
repeat=${REPEAT:-3}
bin=$build/app/chambercal
export CHAMBERCAL_BENCH_MB=$mb CHAMBERCAL_BENCH_LOG=$log
# Generates $log, $log.plan.csv (and $log.gz) when missing or of another size.
"$build/ingest/ingest_benchmark" --benchmark_filter='BM_CountLines|BM_IngestGzip/1' >/dev/null

median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
wall() {  # wall time of "$@" in seconds
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >/dev/null 2>&1
  t1=$(date +%s.%N)
  echo "$t1 - $t0" | bc -l
}
peak_kb() { /usr/bin/time -f %M "$@" 2>&1 >/dev/null | tail -1; }

cat "$log" >/dev/null  # warm the page cache
size=$(stat -c %s "$log")
echo "log: $log ($((size / 1000000)) MB), load: $(cut -d' ' -f1-3 /proc/loadavg)"
wc_s=$(for _ in $(seq "$repeat"); do wall wc -l "$log"; done | median)
printf 'wc -l                  %7.3f s  %6.0f MB/s\n' "$wc_s" "$(echo "$size / 1000000 / $wc_s" | bc -l)"
for threads in 1 2; do
  s=$(for _ in $(seq "$repeat"); do
        wall "$bin" ingest "$log" --plan "$log.plan.csv" -o /tmp/chambercal_bench_out.json --threads $threads
      done | median)
  kb=$(peak_kb "$bin" ingest "$log" --plan "$log.plan.csv" -o /tmp/chambercal_bench_out.json --threads $threads)
  printf 'ingest --threads %d     %7.3f s  %6.0f MB/s  %.2f x wc -l  peak %d MB\n' "$threads" "$s" \
    "$(echo "$size / 1000000 / $s" | bc -l)" "$(echo "$s / $wc_s" | bc -l)" $((kb / 1024))
done
gz_size=$(stat -c %s "$log.gz")
s=$(wall "$bin" ingest "$log.gz" --plan "$log.plan.csv" -o /tmp/chambercal_bench_out.json)
printf 'ingest (gzip, %d MB)  %7.3f s  %6.0f MB/s of text\n' $((gz_size / 1000000)) "$s" \
  "$(echo "$size / 1000000 / $s" | bc -l)"
base=$(peak_kb "$bin" --version)
echo "(peak memory includes the chambercal binary's own baseline of $((base / 1024)) MB; the"
echo " library alone: see peak_rss_MB of ingest_benchmark)"
rm -f /tmp/chambercal_bench_out.json
