#!/usr/bin/env bash
# The largest model (most registered images, from images.bin's count) under a
# folder of numbered models (colmap's layout); prints its path, or nothing.
# The benchmarks' helper: scripts/largest_model.sh FOLDER
set -euo pipefail
best="" n=-1
for m in "${1:?usage: scripts/largest_model.sh FOLDER}"/*/; do
  [ -f "$m/images.bin" ] || continue
  k="$(python3 -c "import struct,sys; print(struct.unpack('<Q', open(sys.argv[1],'rb').read(8))[0])" "$m/images.bin")"
  if [ "$k" -gt "$n" ]; then n="$k"; best="${m%/}"; fi
done
echo "$best"
