#!/usr/bin/env bash
# Installs every Debian 12 package the project needs to build, test and run.
# Idempotent and non-interactive; run as root (or with sudo available).
# Usage: scripts/install_deps.sh [--tests]   (--tests: also what only the tests use)
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config
  libtorch-dev            # LibTorch 1.13 (CPU)
  colmap                  # COLMAP 3.8, driven as a subprocess
  libopenblas0-pthread    # BLAS for LibTorch/colmap (colmap pulls ATLAS; OpenBLAS is ~5x faster here)
  libceres-dev libopencv-dev libeigen3-dev libsqlite3-dev libexif-dev
  libgtest-dev libgmock-dev
  time python3            # scripts/benchmark.sh: peak memory and its table
  slurm-wlm munge         # tests/slurm: a single-node Slurm for the cluster scripts' test
)
if [ "${1:-}" = "--tests" ]; then
  PACKAGES+=(chromium)    # the report page's test loads it headless
fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install_deps: installing ${missing[*]}"
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install_deps: done"
