#!/usr/bin/env bash
# Installs the dependencies, builds, and runs the whole test suite with ctest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/install_deps.sh" --tests
"$ROOT/scripts/build.sh"
cd "$ROOT/build"
ctest --output-on-failure -j1 "$@"
