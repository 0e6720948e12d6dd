#!/usr/bin/env bash
# Runs the chambercal benchmark (bench/run.py) with Debian's Python, which has the packages the
# peers need (python3-pandas python3-numpy python3-scipy python3-matplotlib).
#   bench/run.sh --quick        small sizes, one run
#   bench/run.sh                full sizes (see bench/README.md)
# Environment: BENCH_PYTHON (default /usr/bin/python3), CHAMBERCAL_BIN (default build/app/chambercal).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${BENCH_PYTHON:-/usr/bin/python3}"
export BENCH_PYTHON="$python"
exec "$python" "$here/run.py" "$@"
