#!/usr/bin/env bash
# Flow accuracy of a model on the shared development data (graf, FlyingChairs,
# KITTI) and on held-out synthetic pairs.
# Usage: [SHARED_DATA=DIR] scripts/eval_model.sh MODEL [rgm eval flow options, e.g. --Matcher.iterations 4,4,2]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
MODEL="${1:?usage: eval_model.sh MODEL [eval flow options]}"
shift
EXTRA=("$@")
DATA="${SHARED_DATA:-$ROOT/../shared/data}"
RGM="$ROOT/build/rgm"
run() { "$RGM" eval flow --Matcher.weights_path "$MODEL" "${EXTRA[@]}" "$@" 2>/dev/null | tail -1; }
echo "model: $MODEL ${EXTRA[*]}"
run --image1 "$DATA/graf/graf1.png" --image2 "$DATA/graf/graf3.png" --homography "$DATA/graf/H1to3p.xml"
run --image1 "$DATA/kitti/000045_10.png" --image2 "$DATA/kitti/000045_11.png" --kitti_flow "$DATA/kitti/gt_000045_10.png"
for f in "$DATA"/flyingchairs/*-img0.ppm; do
  id="$(basename "$f" -img0.ppm)"
  run --image1 "$f" --image2 "$DATA/flyingchairs/$id-img1.ppm" --flo "$DATA/flyingchairs/$id-gt.flo"
done
run --synthetic 32
