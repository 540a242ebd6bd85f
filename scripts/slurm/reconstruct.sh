#!/usr/bin/env bash
# rgm reconstruct on a Slurm cluster: database creation, then a job array of
# N matching shards (`rgm match --Shard.index $SLURM_ARRAY_TASK_ID`), then one
# job that merges the shards, verifies and maps, each after the one before
# succeeded (--dependency=afterok). The workspace must be on a file system
# that every node sees. Prints the three job ids.
#
# Usage:
#   scripts/slurm/reconstruct.sh --image_path IMAGES --workspace_path WS --shards N
#       [--rgm PATH] [--reader_options "..."] [--match_options "..."] [--map_options "..."]
#       [--sbatch "extra sbatch options for every job"]
# A shard that failed: `sbatch --array=I WS/slurm/match.sh`, then `sbatch WS/slurm/finish.sh`
# (the shard resumes from its file; the merge checks that every shard is complete).
set -euo pipefail

IMAGES="" WS="" SHARDS="" RGM="" READER="" MATCH="" MAP="" SBATCH=""
while [ $# -gt 0 ]; do
  case "$1" in
    --image_path) IMAGES="$2"; shift 2 ;;
    --workspace_path) WS="$2"; shift 2 ;;
    --shards) SHARDS="$2"; shift 2 ;;
    --rgm) RGM="$2"; shift 2 ;;
    --reader_options) READER="$2"; shift 2 ;;
    --match_options) MATCH="$2"; shift 2 ;;
    --map_options) MAP="$2"; shift 2 ;;
    --sbatch) SBATCH="$2"; shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "reconstruct.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[ -n "$IMAGES" ] && [ -n "$WS" ] && [ -n "$SHARDS" ] || { echo "reconstruct.sh: --image_path, --workspace_path and --shards are required" >&2; exit 2; }
[[ "$SHARDS" =~ ^[1-9][0-9]*$ ]] || { echo "reconstruct.sh: --shards must be a positive integer, not '$SHARDS'" >&2; exit 2; }
[ -d "$IMAGES" ] || { echo "reconstruct.sh: $IMAGES: image folder does not exist" >&2; exit 2; }
command -v sbatch >/dev/null || { echo "reconstruct.sh: sbatch not found (is this a Slurm submit host?)" >&2; exit 2; }
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
[ -n "$RGM" ] || RGM="$ROOT/build/rgm"
[ -x "$RGM" ] || { echo "reconstruct.sh: $RGM: the rgm binary does not exist (build it or pass --rgm)" >&2; exit 2; }
mkdir -p "$WS/slurm"
WS="$(cd "$WS" && pwd)"
IMAGES="$(cd "$IMAGES" && pwd)"
DB="$WS/database.db"
SHARD_PATHS=""
for ((i = 0; i < SHARDS; i++)); do SHARD_PATHS+="${SHARD_PATHS:+,}$DB.shard-$i-of-$SHARDS"; done

# The job scripts, kept in the workspace so that a failed part can be resubmitted.
cat > "$WS/slurm/database.sh" <<JOB
#!/usr/bin/env bash
#SBATCH --job-name=rgm-database
#SBATCH --output=$WS/slurm/database-%j.log
set -euo pipefail
"$RGM" database_creator --database_path "$DB" --image_path "$IMAGES" $READER
JOB
cat > "$WS/slurm/match.sh" <<JOB
#!/usr/bin/env bash
#SBATCH --job-name=rgm-match
#SBATCH --output=$WS/slurm/match-%A-%a.log
set -euo pipefail
"$RGM" match --database_path "$DB" --image_path "$IMAGES" --Shard.index "\$SLURM_ARRAY_TASK_ID" --Shard.count $SHARDS $MATCH
JOB
cat > "$WS/slurm/finish.sh" <<JOB
#!/usr/bin/env bash
#SBATCH --job-name=rgm-finish
#SBATCH --output=$WS/slurm/finish-%j.log
set -euo pipefail
"$RGM" merge_shards --database_path "$DB" --image_path "$IMAGES" --shard_paths "$SHARD_PATHS" $MATCH
"$RGM" verify --database_path "$DB"
"$RGM" map --database_path "$DB" --image_path "$IMAGES" --workspace_path "$WS" $MAP
JOB
chmod +x "$WS/slurm/"*.sh

# shellcheck disable=SC2086
DB_JOB=$(sbatch --parsable $SBATCH "$WS/slurm/database.sh")
# shellcheck disable=SC2086
MATCH_JOB=$(sbatch --parsable $SBATCH --array=0-$((SHARDS - 1)) --dependency=afterok:"$DB_JOB" "$WS/slurm/match.sh")
# shellcheck disable=SC2086
FINISH_JOB=$(sbatch --parsable $SBATCH --dependency=afterok:"$MATCH_JOB" "$WS/slurm/finish.sh")
echo "database job: $DB_JOB"
echo "matching job array: $MATCH_JOB (shards 0-$((SHARDS - 1)))"
echo "merge + verify + map job: $FINISH_JOB"
echo "logs: $WS/slurm/; model: $WS/sparse/0 when job $FINISH_JOB has finished"
