#!/usr/bin/env bash
# tests/vcan/session.sh HIL SPEC.json [BIN_DIR]: the part of tests/vcan/run.sh that needs vcan0 (it runs inside
# tests/vcan/vm.sh, in the VM or on a host with vcan). Writes into $VCAN_OUT:
#   inproc/              hil run on the in-process bus: the reference, on the same (virtual) machine
#   lockstep/            hil run --iface vcan0 --controller sil --timing lockstep (metrics.json, trace.csv, ...)
#   realtime/            the same with --timing realtime, 10 s
#   capture.log          candump -L of vcan0 during the lockstep run (the observers' stop frame removed)
#   alive.json           the python-can listener's verdict on the alive counters (alive_check.py)
#   session.json         exit codes and wall times of the runs
#   *.log                the output of each program
# With BIN_DIR it first runs the transport self-test (echo-check.sh BIN_DIR) while the python-can
# listener is still importing (that takes 20 s under TCG), before any observer binds to vcan0.
# It exits non-zero only when the self-test fails or the observers cannot start; evaluate.py judges.
# Environment: VCAN_HIL_ARGS (default "--compensation on --duration 20 --quiet"), VCAN_RT_SECONDS (10),
# VCAN_PY (the Python interpreter), VCAN_IFACE (vcan0), VCAN_CONTROLLER (sil).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
VCAN_TAG=session
# shellcheck source=tests/vcan/lib.sh
. "$here/lib.sh"

hil=${1:?usage: session.sh HIL SPEC.json}
spec=${2:?usage: session.sh HIL SPEC.json}
selftest_bin=${3:-}
out=${VCAN_OUT:?VCAN_OUT is not set (run me through tests/vcan/vm.sh)}
iface=${VCAN_IFACE:-vcan0}
py=${VCAN_PY:-python3}
controller=${VCAN_CONTROLLER:-sil}
read -r -a hil_args <<<"${VCAN_HIL_ARGS:---compensation on --duration 20 --quiet}"
rt_seconds=${VCAN_RT_SECONDS:-10}
stop_id=7FF

tmp=$(mktemp -d)
pids=()
# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
    local p
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    rm -rf "$tmp"
}
trap cleanup EXIT

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN{printf "%.2f", b-a}'; }

# --- observers ------------------------------------------------------------------------------------
# candump: log format, line-buffered (so the stop frame shows when it is through), deep receive
# queue, drops reported as DROPCOUNT lines.
t=$(now)
"$py" "$here/alive_check.py" --iface "$iface" --spec "$spec" --ready "$tmp/alive.ready" \
    --go "$tmp/alive.go" --out "$out/alive.json" --stop-id "0x$stop_id" >"$out/alive_check.log" 2>&1 &
al_pid=$!
pids+=("$al_pid")
if [ -n "$selftest_bin" ]; then
    "$here/echo-check.sh" "$selftest_bin" 50 || die "the transport self-test over $iface failed"
fi

# --- reference: the same scenario on the in-process bus, here, next to the vcan0 runs ---------------
say "in-process reference: hil run ${hil_args[*]}"
t=$(now)
set +e
"$hil" run "${hil_args[@]}" --out "$out/inproc" >"$out/inproc.log" 2>&1
ip_rc=$?
set -e
ip_wall=$(since "$t")
say "in-process run: exit $ip_rc after ${ip_wall}s"
[ "$ip_rc" -eq 0 ] || tail -n 20 "$out/inproc.log" >&2

t=$(now)
stdbuf -oL candump -L -d -r 268435456 "$iface" >"$tmp/capture.raw" 2>"$out/candump.log" &
cd_pid=$!
pids+=("$cd_pid")
touch "$tmp/alive.go"
until [ -e "$tmp/alive.ready" ]; do
    kill -0 "$al_pid" 2>/dev/null || die "the python-can listener did not start: $(cat "$out/alive_check.log")"
    [ "$(since "$t" | cut -d. -f1)" -lt 120 ] || die "the python-can listener was not ready within 120 s"
    sleep 0.2
done
kill -0 "$cd_pid" 2>/dev/null || die "candump did not start: $(cat "$out/candump.log")"
say "observers ready after $(since "$t")s (candump, python-can listener)"

# --- lockstep session -------------------------------------------------------------------------------
say "hil run --iface $iface --controller $controller --timing lockstep ${hil_args[*]}"
t=$(now)
set +e
"$hil" run --iface "$iface" --controller "$controller" --timing lockstep "${hil_args[@]}" \
    --out "$out/lockstep" >"$out/lockstep.log" 2>&1
ls_rc=$?
set -e
ls_wall=$(since "$t")
say "lockstep run: exit $ls_rc after ${ls_wall}s"
[ "$ls_rc" -eq 0 ] || tail -n 20 "$out/lockstep.log" >&2

# Stop the observers: a frame outside the protocol, after every frame of the session.
cansend "$iface" "$stop_id#00"
t=$(now)
while kill -0 "$al_pid" 2>/dev/null; do
    [ "$(since "$t" | cut -d. -f1)" -lt 300 ] || die "the python-can listener did not finish within 300 s"
    sleep 0.2
done
set +e
wait "$al_pid"
al_rc=$?
set -e
until grep -q " $stop_id#" "$tmp/capture.raw"; do
    [ "$(since "$t" | cut -d. -f1)" -lt 300 ] || die "candump did not see the stop frame within 300 s"
    sleep 0.2
done
kill "$cd_pid" 2>/dev/null || true
wait "$cd_pid" 2>/dev/null || true
grep -v " $stop_id#" "$tmp/capture.raw" >"$out/capture.log" || true
say "observers done $(since "$t")s after the run (python-can listener exit $al_rc)"

# --- real-time run ------------------------------------------------------------------------------------
rt_args=()
skip=0
for a in "${hil_args[@]}"; do
    if [ "$skip" -eq 1 ]; then
        skip=0
        continue
    fi
    case "$a" in --duration) skip=1 ;; --duration=*) ;; *) rt_args+=("$a") ;; esac
done
say "hil run --iface $iface --controller $controller --timing realtime --duration $rt_seconds"
t=$(now)
set +e
"$hil" run --iface "$iface" --controller "$controller" --timing realtime "${rt_args[@]}" \
    --duration "$rt_seconds" --out "$out/realtime" >"$out/realtime.log" 2>&1
rt_rc=$?
set -e
rt_wall=$(since "$t")
say "real-time run: exit $rt_rc after ${rt_wall}s"
[ "$rt_rc" -eq 0 ] || tail -n 20 "$out/realtime.log" >&2

printf '{"where": "%s", "realtime_s": %s, "inproc_rc": %d, "inproc_wall_s": %s, "lockstep_rc": %d, "lockstep_wall_s": %s, "alive_rc": %d, "realtime_rc": %d, "realtime_wall_s": %s, "nproc": %d}\n' \
    "${VCAN_WHERE:-?}" "$rt_seconds" "$ip_rc" "$ip_wall" "$ls_rc" "$ls_wall" "$al_rc" "$rt_rc" "$rt_wall" "$(nproc)" >"$out/session.json"
