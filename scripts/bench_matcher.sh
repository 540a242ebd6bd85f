#!/usr/bin/env bash
# Matcher speed benchmark (prints figures; not a test). Appends nothing by
# itself: redirect to update BENCHMARKS.md.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/build.sh" rgm_bench_matcher >/dev/null
B="$ROOT/build/rgm_bench_matcher"
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
"$B" --matmul
for preset in small paper; do
  for size in "512 384" "1024 768"; do
    reps=3
    [ "$preset" = paper ] && reps=1
    "$B" $preset $size $reps
  done
done
