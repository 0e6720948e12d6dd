#!/usr/bin/env bash
# Installs the Debian packages chambercal needs, only those that are missing.
#   scripts/install-deps.sh           build + run (the demo)
#   scripts/install-deps.sh --test    also what the test suite uses
#   scripts/install-deps.sh --bench   also what the benchmarks compare against
#   scripts/install-deps.sh --slurm   also a one-node Slurm (scripts/slurm_test.sh)
# The Python module (python/) needs pybind11, the Python headers and numpy.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libeigen3-dev libsuitesparse-dev coinor-libipopt-dev
  libopenimageio-dev openimageio-tools libcairo2-dev fonts-dejavu-core
  nlohmann-json3-dev libcli11-dev libfmt-dev zlib1g-dev libisal-dev libsqlite3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  pybind11-dev python3-pybind11 python3-dev python3-numpy
)
for arg in "$@"; do
  case "$arg" in
    --test) packages+=(chromium python3) ;;
    --bench) packages+=(python3-pandas python3-numpy python3-scipy python3-matplotlib time) ;;
    --fuzz) packages+=(clang libclang-rt-14-dev) ;;
    --slurm) packages+=(slurm-wlm munge) ;;
    *) echo "install-deps.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done

# One dpkg-query for the whole list (one per package cost ~2-3 s on a loaded
# machine, paid by every make demo/test run); packages dpkg does not know are
# simply absent from its answer.
declare -A installed=()
while IFS=$'\t' read -r name status; do
  if [ "$status" = "install ok installed" ]; then installed["${name%%:*}"]=1; fi
done < <(dpkg-query -W -f='${Package}\t${Status}\n' "${packages[@]}" 2>/dev/null || true)
missing=()
for p in "${packages[@]}"; do
  if [ -z "${installed[$p]:-}" ]; then missing+=("$p"); fi
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "install-deps.sh: installing ${missing[*]}" >&2
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null; then sudo="sudo"; else
    echo "install-deps.sh: need root (or sudo) to install: ${missing[*]}" >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
