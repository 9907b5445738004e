#!/usr/bin/env bash
# tests/slurm/run.sh: the Slurm recipe of docs/campaign.md ("Sharding on a cluster"), run as
# written on a single-node Slurm this script starts (Debian's slurm-wlm and munge, installed when
# missing; their daemons run in the foreground in a temporary folder, on ports of their own, and
# are stopped by their PIDs at the end):
#
#   1. the array of SHARDS=4 shards and the afterany merge, with shard 3 made to fail (its
#      folder's name taken by a file): the merge runs anyway, names shard 3 and the command that
#      runs it again, merges nothing, and fails;
#   2. shard 3 submitted again alone (--array=3, SHARDS=4) and the merge again: it completes;
#   3. the merged campaign.csv, summary.json and figures are byte-identical to an unsharded
#      `hil campaign` of the same draws.
#
# Submitted from a folder that links the repository's scripts/ and target/, with $SCRATCH unset:
# the jobs use the recipe's own defaults (OUT under results/ there). Small: 8 draws of 6 s.
# Exit 0 when all holds. Environment: SLURM_TEST_TIMEOUT (s, per wait; default 600).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
t_start=$(date +%s)
say() { echo "slurm-test: $*"; }
die() {
    echo "slurm-test: FAIL: $*" >&2
    exit 1
}
limit=${SLURM_TEST_TIMEOUT:-600}

# --- what it needs ----------------------------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    [ "$(id -u)" = 0 ] || die "slurm-wlm and munge are missing and this is not root: apt-get install slurm-wlm munge"
    # Package lists older than a day are refreshed first.
    if [ -z "$(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -mmin -1440 2>/dev/null)" ]; then
        apt-get update -qq
    fi
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi
[ "$(id -u)" = 0 ] || die "the test runs slurmd, which needs root"
cargo build --release -q -p host-hil
hil=$root/target/release/hil

# --- a single-node Slurm of our own -----------------------------------------------------------
tmp=$(mktemp -d /tmp/hil-slurm.XXXXXX)
pids=()
cleanup() {
    local rc=$?
    # Only the daemons this script started, by their PIDs.
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    if [ "$rc" -ne 0 ]; then
        for f in "$tmp"/slurmctld.log "$tmp"/slurmd.log "$tmp"/munged.log "$tmp"/sub/slurm-*.out; do
            [ -f "$f" ] && { echo "--- $f"; tail -n 20 "$f"; }
        done
    fi
    rm -rf "$tmp"
    exit "$rc"
}
trap cleanup EXIT
mkdir -p "$tmp/state" "$tmp/spool" "$tmp/munge"
chmod 700 "$tmp/munge"
dd if=/dev/urandom of="$tmp/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge/munge.key"
munged -F --force --key-file="$tmp/munge/munge.key" --socket="$tmp/munge/socket" \
    --pid-file="$tmp/munge/pid" --seed-file="$tmp/munge/seed" >"$tmp/munged.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [ -S "$tmp/munge/socket" ] && break; sleep 0.1; done
[ -S "$tmp/munge/socket" ] || die "munged did not start: $(tail -n 3 "$tmp/munged.log" 2>/dev/null)"

node=$(hostname -s)
# Ports of our own, so that a Slurm already on this machine is left alone.
port=$((20000 + $$ % 20000))
cat >"$tmp/slurm.conf" <<EOF
ClusterName=hiltest
SlurmctldHost=$node
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
AuthInfo=socket=$tmp/munge/socket
CredType=cred/munge
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
MinJobAge=3600
NodeName=$node CPUs=$(nproc) State=UNKNOWN
PartitionName=hil Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$tmp/slurm.conf
slurmctld -D -f "$SLURM_CONF" >>"$tmp/slurmctld.log" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >>"$tmp/slurmd.log" 2>&1 &
pids+=($!)
t0=$(date +%s)
until sinfo -h -N -o '%T' 2>/dev/null | grep -qx 'idle'; do
    [ $(($(date +%s) - t0)) -lt 120 ] || die "the node did not come up within 120 s: $(sinfo -N 2>&1 | tail -n 2)"
    sleep 0.5
done
say "single-node Slurm $(sinfo -V | cut -d' ' -f2) up in $(($(date +%s) - t0)) s (node $node, $(nproc) CPUs)"

# wait_job JOB: until every task of JOB has left the queue; prints their states.
wait_job() {
    local t0
    t0=$(date +%s)
    while [ -n "$(squeue -h -j "$1" 2>/dev/null)" ]; do
        [ $(($(date +%s) - t0)) -lt "$limit" ] || die "job $1 still queued or running after $limit s: $(squeue -j "$1")"
        # A request this node can never meet waits forever: say so now.
        if squeue -h -j "$1" -o '%r' | grep -qE 'PartitionConfig|BadConstraints|Resources.*never'; then
            die "job $1 cannot run on this node: $(squeue -j "$1")"
        fi
        sleep 1
    done
    scontrol show job -o "$1" | grep -o 'JobState=[A-Z_]*' | cut -d= -f2 | sort | uniq -c | tr -s ' \n' ' '
}

# --- the recipe, as docs/campaign.md writes it ------------------------------------------------
sub=$tmp/sub
mkdir -p "$sub"
ln -s "$root/scripts" "$sub/scripts"
ln -s "$root/target" "$sub/target"
cd "$sub"
unset SCRATCH
export DRAWS=8 SEED=3 HIL_ARGS="--duration 6"
N=4
# sbatch options on the command line override the scripts' #SBATCH lines: one CPU per task
# on this small node (the recipe asks for 4).
cpus=--cpus-per-task=1
out=$sub/results/campaign-seed$SEED
# Shard 3 cannot make its folder: a file has its name.
mkdir -p "$out"
: >"$out/shard-3"

jid=$(sbatch --parsable "$cpus" --array=1-$N --export=ALL,SHARDS=$N scripts/slurm/campaign.sbatch)
mid=$(sbatch --parsable --dependency=afterany:"$jid" --export=ALL,SHARDS=$N scripts/slurm/merge.sbatch)
say "array $jid: $(wait_job "$jid")"
say "merge $mid: $(wait_job "$mid")"
scontrol show job -o "$mid" | grep -q 'JobState=FAILED' || die "the merge with shard 3 missing did not fail"
log=$(cat "slurm-$mid.out")
grep -q "shard(s) 3 of 4 did not finish" <<<"$log" || die "the merge did not name shard 3: $log"
grep -q -- "--array=3 --export=ALL,SHARDS=4" <<<"$log" || die "the merge did not say how to run shard 3 again: $log"
[ ! -e "$out/all" ] || die "the merge merged without shard 3"
for k in 1 2 4; do
    grep -qs '"state": *"complete"' "$out/shard-$k/run.json" || die "shard $k did not complete"
done
say "the merge named the missing shard: $(grep -m1 'shard(s)' <<<"$log")"

# --- shard 3 again, alone, and the merge --------------------------------------------------------
rm "$out/shard-3"
jid=$(sbatch --parsable "$cpus" --array=3 --export=ALL,SHARDS=$N scripts/slurm/campaign.sbatch)
mid=$(sbatch --parsable --dependency=afterany:"$jid" --export=ALL,SHARDS=$N scripts/slurm/merge.sbatch)
say "shard 3 again, job $jid: $(wait_job "$jid")"
say "merge $mid: $(wait_job "$mid")"
scontrol show job -o "$jid" | grep -q 'JobState=COMPLETED' || die "shard 3 failed again: $(cat "slurm-${jid}_3.out")"
scontrol show job -o "$mid" | grep -q 'JobState=COMPLETED' || die "the merge failed: $(cat "slurm-$mid.out")"

# --- the same campaign unsharded: byte for byte -------------------------------------------------
"$hil" campaign --draws "$DRAWS" --seed "$SEED" --duration 6 --jobs 2 --quiet --out "$tmp/ref" >/dev/null
n=0
for f in "$tmp/ref"/campaign.csv "$tmp/ref"/summary.json "$tmp/ref"/*.svg; do
    b=$(basename "$f")
    cmp -s "$f" "$out/all/$b" || die "$b of the merged shards differs from the unsharded campaign's"
    n=$((n + 1))
done
say "merged = unsharded, byte for byte: $n files (campaign.csv, summary.json, $((n - 2)) figures)"
say "passed in $(($(date +%s) - t_start)) s"
