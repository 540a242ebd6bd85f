#!/usr/bin/env bash
# Runs scripts/slurm/reconstruct.sh with 3 shards on IMAGES into WS under
# the Slurm of SLURM_CONF (tests/slurm/single_node.sh), waits for its jobs,
# and fails unless the model WS/sparse/0 was written. The array's tasks run
# with different --Matcher.threads (1, 2, 1), as nodes of other core counts.
# Usage: tests/slurm/reconstruct_test.sh IMAGES WS RGM MODEL
set -euo pipefail
IMAGES="$1" WS="$2" RGM="$3" MODEL="$4"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
OUT="$("$ROOT/scripts/slurm/reconstruct.sh" --image_path "$IMAGES" --workspace_path "$WS" --shards 3 --rgm "$RGM" \
  --match_options "--Matcher.weights_path $MODEL --Matcher.max_image_size 128 --Matcher.threads \$((\${SLURM_ARRAY_TASK_ID:-0}%2+1))" \
  --map_options "--Mapper.min_model_size 3")"
echo "$OUT"
JOBS="$(echo "$OUT" | sed -n 's/^[^:]*job[^:]*: \([0-9]*\).*/\1/p' | tr '\n' ',' | sed 's/,$//')"
[ -n "$JOBS" ] || { echo "reconstruct_test.sh: no job ids in the output" >&2; exit 1; }
for _ in $(seq 900); do
  [ -z "$(squeue -h -j "$JOBS" 2>/dev/null)" ] && break
  sleep 0.5
done
if [ -n "$(squeue -h -j "$JOBS" 2>/dev/null)" ]; then
  echo "reconstruct_test.sh: jobs still queued after 450 s:" >&2; squeue >&2; exit 1
fi
if [ ! -d "$WS/sparse/0" ]; then
  echo "reconstruct_test.sh: no model; the job logs:" >&2
  tail -n 15 "$WS"/slurm/*.log >&2 || true
  exit 1
fi
for t in 1 2; do
  grep -q "CPU $t threads" "$WS"/slurm/match-*.log || { echo "reconstruct_test.sh: no shard ran with $t threads" >&2; exit 1; }
done
echo "reconstruct_test.sh: model written by jobs $JOBS"
