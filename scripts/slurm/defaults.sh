# scripts/slurm/defaults.sh: the settings of the campaign's Slurm jobs (campaign.sbatch,
# merge.sbatch), each overridable from the environment of `sbatch` (which --export=ALL passes
# on). Nothing here needs a site-specific variable: $SCRATCH is used where the site sets it.
#
#   SHARDS   the number of shards, the N of `sbatch --array=1-N` (required: given explicitly,
#            so a single shard can be submitted again with --array=K)
#   DRAWS    draws of the campaign (2000)
#   SEED     its seed (1)
#   OUT      its folder: OUT/shard-K per shard, OUT/all merged
#            (default $SCRATCH/campaign-seedSEED, or results/campaign-seedSEED under the
#            directory sbatch was run from when $SCRATCH is unset)
#   HIL      the hil binary (default target/release/hil under that directory)
#   HIL_ARGS more arguments for `hil campaign` (e.g. "--duration 6 --spread my.toml")
# shellcheck shell=bash
: "${SHARDS:?set SHARDS to the number of shards: sbatch --array=1-N --export=ALL,SHARDS=N ...}"
case "$SHARDS" in '' | *[!0-9]* | 0) echo "SHARDS must be a positive whole number, got '$SHARDS'" >&2; exit 2 ;; esac
here=${SLURM_SUBMIT_DIR:-$PWD}
DRAWS=${DRAWS:-2000}
SEED=${SEED:-1}
OUT=${OUT:-${SCRATCH:-$here/results}/campaign-seed$SEED}
HIL=${HIL:-$here/target/release/hil}
read -r -a HIL_EXTRA <<<"${HIL_ARGS:-}"
[ -x "$HIL" ] || { echo "no hil binary at $HIL: build it (cargo build --release -p host-hil) or set HIL" >&2; exit 2; }
