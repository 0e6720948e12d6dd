#!/bin/sh
# The installed tree works on its own: installs the build into a temporary
# prefix, then
#  - runs the installed binary from another folder with an empty environment:
#    simulate, ingest with a sensor profile named (found in the prefix's
#    share/chambercal/profiles), fit, thermal, and report, whose PNG module
#    must be the prefix's lib/chambercal/libchambercal_png.so;
#  - builds examples/consumer against the prefix twice, with
#    find_package(chambercal) (CMAKE_PREFIX_PATH) and with pkg-config
#    (PKG_CONFIG_PATH), runs both on the model.json of that pipeline and
#    compares their output with the same program linked against this build
#    tree's libraries (chambercal_consumer_example), byte for byte;
#  - when this build has the Python module (python/): imports it from the
#    prefix's site-packages folder with the build's Python and nothing else
#    on its path, and prints the consumer's lines from Model.apply and
#    Model.apply_covariance, which must equal the in-tree program's, byte
#    for byte.
#
#   tests/install_test.sh SOURCE_DIR BUILD_DIR LIBDIR CONSUMER_EXAMPLE
#
# LIBDIR is CMAKE_INSTALL_LIBDIR; CONSUMER_EXAMPLE the in-tree program.
set -eu
src=$(cd "$1" && pwd -P)
build=$(cd "$2" && pwd -P)
libdir=$3
in_tree_consumer=$4

tmp=$(mktemp -d "${TMPDIR:-/tmp}/chambercal-install-test.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
tmp=$(cd "$tmp" && pwd -P)
prefix=$tmp/prefix
work=$tmp/work
mkdir -p "$work"

fail() {
  echo "install_test: FAIL: $*" >&2
  exit 1
}

cmake --install "$build" --prefix "$prefix" >"$tmp/install.log" || {
  cat "$tmp/install.log" >&2
  fail "cmake --install failed"
}
for f in bin/chambercal lib/chambercal/libchambercal_png.so \
  share/chambercal/profiles/adxl345_itg3200.json \
  include/chambercal/core/artifacts.h include/chambercal/thermal/compensator.h \
  "$libdir/libchambercal_core.a" "$libdir/libchambercal_compensation.a" \
  "$libdir/cmake/chambercal/chambercalConfig.cmake" "$libdir/pkgconfig/chambercal.pc"; do
  [ -f "$prefix/$f" ] || fail "not installed: $f"
done

for f in bin/chambercal lib/chambercal/libchambercal_png.so; do
  if ldd "$prefix/$f" | grep -q 'not found'; then
    fail "$f: shared libraries not found: $(ldd "$prefix/$f" | grep 'not found')"
  fi
done

# The installed binary, run in $work with nothing in the environment but PATH
# (no CHAMBERCAL_PROFILES_DIR, no LD_LIBRARY_PATH).
chambercal() {
  (cd "$work" && env -i PATH=/usr/bin:/bin "$prefix/bin/chambercal" "$@")
}

# A short sweep (as examples/batch/batch_makefile_test.cc): three plateaus,
# a fast chamber, 1.5 s holds.
chambercal simulate --seed 7 --plateaus=-10,20,50 --hold-s 1.5 --noise-interval-s 10 \
  --dwell-after-s 2 --ramp-c-per-min 30 --sensor-lag-s 10 --self-heating-tau-s 10 \
  --min-soak-s 10 --settle-c-per-min 0.2 -o sim >/dev/null

# An unknown profile name: the error names the folder searched, which must be
# the prefix's (the build also knows the source tree's datasets/profiles).
if chambercal ingest sim/log.csv --profile no_such_profile -o x.json 2>"$tmp/err"; then
  fail "ingest with an unknown profile succeeded"
fi
grep -qF "unknown sensor profile 'no_such_profile' in $prefix/share/chambercal/profiles" "$tmp/err" ||
  fail "profiles not looked up in the prefix: $(cat "$tmp/err")"

chambercal ingest sim/log.csv --plan sim/plan.csv --profile adxl345_itg3200 \
  -o plateaus.json >/dev/null
chambercal fit plateaus.json -o fit.json >/dev/null
chambercal thermal fit.json -o model.json >/dev/null
(cd "$work" && env -i PATH=/usr/bin:/bin LD_DEBUG=files "$prefix/bin/chambercal" report \
  --plateaus plateaus.json --fit fit.json --model model.json -o report) \
  >/dev/null 2>"$tmp/ld_debug" || {
  grep -v '^ *[0-9]*:' "$tmp/ld_debug" >&2
  fail "report failed"
}
[ -f "$work/report/index.html" ] || fail "report wrote no index.html"
ls "$work"/report/*.png >/dev/null 2>&1 || fail "report wrote no PNG"
# glibc's loader names every object it opens ("file=<path> [0];  dynamically
# loaded by ..."): the module must come from the prefix, nothing else from it.
module=$(grep -o 'file=[^ ]*libchambercal_png\.so' "$tmp/ld_debug" | sed -n '1s/^file=//p')
[ "$module" = "$prefix/bin/../lib/chambercal/libchambercal_png.so" ] ||
  fail "PNG module loaded from '$module', not from the prefix"

# The consumer, with find_package(chambercal).
cmake -S "$src/examples/consumer" -B "$tmp/consumer" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$prefix" >"$tmp/consumer.log" || {
  cat "$tmp/consumer.log" >&2
  fail "configuring examples/consumer failed"
}
grep -qF "from $prefix/$libdir/cmake/chambercal" "$tmp/consumer.log" ||
  fail "find_package(chambercal) did not find the prefix's package"
cmake --build "$tmp/consumer" >>"$tmp/consumer.log" 2>&1 || {
  cat "$tmp/consumer.log" >&2
  fail "building examples/consumer failed"
}

# The consumer, with pkg-config.
pc_flags=$(PKG_CONFIG_PATH="$prefix/$libdir/pkgconfig" pkg-config --cflags --libs chambercal) ||
  fail "pkg-config --cflags --libs chambercal failed"
case "$pc_flags" in
*"-I$prefix/$libdir/pkgconfig/../../include/chambercal"* | *"-I$prefix/include/chambercal"*) ;;
*) fail "pkg-config flags do not name the prefix: $pc_flags" ;;
esac
# shellcheck disable=SC2086 # the flags are words
c++ -std=c++17 -O2 "$src/examples/consumer/main.cc" -o "$tmp/consumer_pc" $pc_flags ||
  fail "building examples/consumer/main.cc with pkg-config's flags failed"

samples=$src/examples/consumer/samples.txt
"$in_tree_consumer" "$work/model.json" "$samples" >"$tmp/expected"
# samples.txt: 5 samples, the last outside the model's range.
[ "$(wc -l <"$tmp/expected")" -eq 5 ] || fail "in-tree consumer: $(cat "$tmp/expected")"
[ "$(grep -c ' clamped$' "$tmp/expected")" -eq 1 ] || fail "in-tree consumer: $(cat "$tmp/expected")"
for bin in "$tmp/consumer/compensate_samples" "$tmp/consumer_pc"; do
  (cd "$work" && env -i PATH=/usr/bin:/bin "$bin" model.json "$samples") >"$tmp/got"
  cmp -s "$tmp/expected" "$tmp/got" ||
    fail "$bin differs from the in-tree Compensator: $(diff "$tmp/expected" "$tmp/got")"
done

# The Python module, installed where CHAMBERCAL_INSTALL_PYTHONDIR says.
cache_value() { sed -n "s/^$1:[A-Z]*=//p" "$build/CMakeCache.txt"; }
if ls "$build"/python/chambercal.*.so >/dev/null 2>&1; then
  python=$(cache_value Python_EXECUTABLE)
  pydir=$prefix/$(cache_value CHAMBERCAL_INSTALL_PYTHONDIR)
  ls "$pydir"/chambercal.*.so >/dev/null 2>&1 || fail "Python module not installed in $pydir"
  (cd "$work" && env -i PATH=/usr/bin:/bin PYTHONPATH="$pydir" "$python" - model.json "$samples" \
    "$pydir") >"$tmp/got" 2>"$tmp/python.err" <<'EOF' || fail "Python module: $(cat "$tmp/python.err")"
import sys
import numpy as np
import chambercal
model_path, samples_path, pydir = sys.argv[1:]
assert chambercal.__file__.startswith(pydir + "/"), chambercal.__file__
model = chambercal.Model(model_path)
for line in open(samples_path):
    fields = line.split("#")[0].split()
    if not fields:
        continue
    sensor, t = fields[0], np.array([float(fields[1])])
    raw = np.array([[float(v) for v in fields[2:]]])
    si = model.apply(raw, t, sensor)[0]
    sigma = np.sqrt(np.diag(model.apply_covariance(raw, t, sensor)[0]))
    print("%s %g: %.17g %.17g %.17g sigma %.6g %.6g %.6g%s" % (
        sensor, t[0], *si, *sigma, " clamped" if model.clamped(t)[0] else ""))
EOF
  cmp -s "$tmp/expected" "$tmp/got" ||
    fail "the installed Python module differs from the in-tree Compensator: $(diff "$tmp/expected" "$tmp/got")"
fi
echo "install_test: ok ($prefix)"
