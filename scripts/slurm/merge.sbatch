#!/bin/bash
# Merge the shards of scripts/slurm/campaign.sbatch into OUT/all, after every task of the
# array has ended, whether it succeeded or not (--dependency=afterany:JOB): a shard that did
# not finish is named, with the command that runs it again, and nothing is merged.
#SBATCH --job-name=hil-merge
#SBATCH --time=00:10:00
set -euo pipefail
# shellcheck source=defaults.sh
source "${SLURM_SUBMIT_DIR:-$PWD}/scripts/slurm/defaults.sh"
missing=()
shards=()
for k in $(seq 1 "$SHARDS"); do
    shards+=("$OUT/shard-$k")
    grep -qs '"state": *"complete"' "$OUT/shard-$k/run.json" || missing+=("$k")
done
if [ "${#missing[@]}" -gt 0 ]; then
    list=$(IFS=,; echo "${missing[*]}")
    {
        echo "hil merge: shard(s) $list of $SHARDS did not finish (their task logs say why; $OUT/shard-K)."
        echo "Run them again (they resume what they finished), then merge:"
        echo "  jid=\$(sbatch --parsable --array=$list --export=ALL,SHARDS=$SHARDS scripts/slurm/campaign.sbatch)"
        echo "  sbatch --dependency=afterany:\$jid --export=ALL,SHARDS=$SHARDS scripts/slurm/merge.sbatch"
    } >&2
    exit 1
fi
exec "$HIL" campaign merge "${shards[@]}" --out "$OUT/all"
