#!/bin/bash
# One shard of a `hil campaign` per array task (docs/campaign.md, "Sharding on a cluster"):
#
#   N=8
#   jid=$(sbatch --parsable --array=1-$N --export=ALL,SHARDS=$N scripts/slurm/campaign.sbatch)
#   sbatch --dependency=afterany:$jid --export=ALL,SHARDS=$N scripts/slurm/merge.sbatch
#
# Submit from the repository's root (scripts/slurm/defaults.sh is read from there). A task that
# was preempted and requeued, or submitted again (sbatch --array=K ...), resumes its shard: the
# runs it finished are kept. Settings: scripts/slurm/defaults.sh.
#SBATCH --job-name=hil-campaign
#SBATCH --cpus-per-task=4
#SBATCH --time=00:30:00
#SBATCH --requeue
#SBATCH --signal=TERM@60
set -euo pipefail
# shellcheck source=defaults.sh
source "${SLURM_SUBMIT_DIR:-$PWD}/scripts/slurm/defaults.sh"
k=${SLURM_ARRAY_TASK_ID:?submit as a job array, one task per shard: sbatch --array=1-$SHARDS ...}
if [ "$k" -lt 1 ] || [ "$k" -gt "$SHARDS" ]; then
    echo "array task $k is not one of the $SHARDS shards (--array=1-$SHARDS)" >&2
    exit 2
fi
dir=$OUT/shard-$k
jobs=${SLURM_CPUS_PER_TASK:-1}
mkdir -p "$OUT"
if [ -f "$dir/campaign.json" ]; then
    exec "$HIL" campaign --resume "$dir" --jobs "$jobs" --quiet
fi
exec "$HIL" campaign --draws "$DRAWS" --seed "$SEED" --jobs "$jobs" --quiet \
    --shard "$k/$SHARDS" --out "$dir" "${HIL_EXTRA[@]}"
