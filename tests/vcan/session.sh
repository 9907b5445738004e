#!/usr/bin/env bash
# tests/vcan/session.sh HIL SPEC.json [BIN_DIR]: the part of tests/vcan/run.sh that needs vcan0 (it runs inside
# tests/vcan/vm.sh, in the VM or on a host with vcan). Writes into $VCAN_OUT:
#   inproc/              hil run on the in-process bus: the reference, on the same (virtual) machine
#   lockstep/            hil run --iface vcan0 --controller sil --timing lockstep (metrics.json, trace.csv, ...)
#   realtime/            the same with --timing realtime, 10 s
#   capture.log          candump -L of vcan0 during the lockstep run (the observers' stop frame removed)
#   alive.json           the python-can listener's verdict on the alive counters (alive_check.py)
#   monitor.json, monitor.txt  `hil monitor --headless-s` during the real-time run: its summary and
#                        last screen
#   monitor-gap.json, monitor-gap-sent.json  a monitor stopped while the lockstep capture is
#                        replayed: its summary, and what was sent
#   session.json         exit codes and wall times of the runs, each phase's budget, which ran out
#   phase                the phase running now (name, start time, budget): what run.sh reports
#                        when the VM as a whole times out
#   *.log                the output of each program
# Every phase runs under a wall-time budget scaled from the speed this (virtual) machine shows at
# the start, under its load then (a 1 s in-process run, `calib/`): a phase that runs out is
# stopped and reported with how far it got (the last trace.csv row).
# With BIN_DIR it first runs the transport self-test (echo-check.sh BIN_DIR) while the python-can
# listener is still importing (that takes 20 s under TCG), before any observer binds to vcan0.
# It exits non-zero only when the self-test fails or the observers cannot start; evaluate.py judges.
# Environment: VCAN_HIL_ARGS (default "--compensation on --duration 6 --quiet"), VCAN_RT_SECONDS (6),
# VCAN_BUDGET_SLACK (4: see "budgets" below; a small value shows what a phase that runs out reports),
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
read -r -a hil_args <<<"${VCAN_HIL_ARGS:---compensation on --duration 6 --quiet}"
rt_seconds=${VCAN_RT_SECONDS:-6}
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

# The scenario's simulated length: the value after --duration in the arguments (default 20 s).
sim_s=20
prev=""
for a in "${hil_args[@]}"; do
    [ "$prev" = --duration ] && sim_s=$a
    case "$a" in --duration=*) sim_s=${a#--duration=} ;; esac
    prev=$a
done

# --- budgets ----------------------------------------------------------------------------------------
# rate: wall seconds per simulated second of the in-process run, measured now (process start
# included, so an overestimate). A phase's budget is SLACK × its cost relative to that run ×
# rate × its simulated seconds, at least a floor. The relative costs were measured in this VM
# (2 vCPU, TCG) on 2026-12-16 with the 6 s session: in-process 7.8 s, lockstep over vcan0 with the
# SIL process 53.6 s (7×: the second process, the socket and the observers' load), the
# observers catching up 10.3 s after it (2× rounded up). SLACK 4: a loaded 2-core host (as of
# 2026-12-16) ran the 20 s lockstep phase in 255 s, 3.2× the idle table's 80 s in docs/vcan.md.
SLACK=${VCAN_BUDGET_SLACK:-4}
rate=1
budget() { # COST SIM_S FLOOR_S
    awk -v k="$SLACK" -v c="$1" -v r="$rate" -v s="$2" -v f="$3" \
        'BEGIN{b = k * c * r * s; if (b < f) b = f; printf "%d", b + 0.5}'
}
timed_out=""
reached=""
# run_phase NAME BUDGET_S DIR CMD...: CMD under the budget; a phase that runs out is reported with
# the simulated time it reached (the last row of DIR/trace.csv); returns CMD's exit code.
run_phase() {
    local name=$1 b=$2 dir=$3 rc
    shift 3
    printf '%s started %s budget %ss\n' "$name" "$(date -u +%H:%M:%S)" "$b" >"$out/phase"
    # The callers run this under `set +e`.
    timeout --kill-after=5 "$b" "$@"
    rc=$?
    if [ "$rc" -eq 124 ] || [ "$rc" -eq 137 ]; then
        # Every case of `hil run` writes into DIR/compensation_on|off: the one written last.
        reached=$(ls -t "$dir"/compensation_*/trace.csv 2>/dev/null | head -n 1 | xargs -r tail -n 1 | cut -d, -f1)
        case "$reached" in '' | t_s) reached=0 ;; esac
        timed_out=$name
        say "error: phase '$name' ran out of its ${b}s budget (${rate}s wall per simulated second measured at the start, slack $SLACK): it got to t = ${reached} s"
    fi
    return "$rc"
}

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

# --- speed of this machine now: 1 s of the scenario in-process ---------------------------------------
t=$(now)
"$hil" run --compensation on --duration 1 --settle 0 --quiet --out "$out/calib" >"$out/calib.log" 2>&1 ||
    die "the calibration run failed: $(tail -n 3 "$out/calib.log")"
rate=$(since "$t")
b_inproc=$(budget 1 "$sim_s" 30)
b_lockstep=$(budget 7 "$sim_s" 60)
b_drain=$(budget 2 "$sim_s" 60)
# Real time is paced by the wall clock; when it cannot keep up it still does not wait for late
# commands, so it is cheaper than lockstep: 3× the in-process rate (22.5 s for the 6 s run that
# day, including its start).
b_rt=$(awk -v r="$rate" -v s="$rt_seconds" -v k="$SLACK" \
    'BEGIN{w = 3 * r * s; if (w < s) w = s; printf "%d", k * w + 30.5}')
say "speed now: ${rate}s wall per simulated second in-process; budgets: in-process ${b_inproc}s, lockstep ${b_lockstep}s, observers ${b_drain}s, real time ${b_rt}s"

# --- reference: the same scenario on the in-process bus, here, next to the vcan0 runs ---------------
say "in-process reference: hil run ${hil_args[*]}"
t=$(now)
set +e
run_phase in-process "$b_inproc" "$out/inproc" "$hil" run "${hil_args[@]}" --out "$out/inproc" \
    >"$out/inproc.log" 2>&1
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
run_phase lockstep "$b_lockstep" "$out/lockstep" \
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
printf 'observers started %s budget %ss\n' "$(date -u +%H:%M:%S)" "$b_drain" >"$out/phase"
while kill -0 "$al_pid" 2>/dev/null; do
    [ "$(since "$t" | cut -d. -f1)" -lt "$b_drain" ] ||
        die "phase 'observers' ran out of its ${b_drain}s budget: the python-can listener had not finished ($(wc -l <"$tmp/capture.raw") frames captured by candump so far)"
    sleep 0.2
done
set +e
wait "$al_pid"
al_rc=$?
set -e
until grep -q " $stop_id#" "$tmp/capture.raw"; do
    [ "$(since "$t" | cut -d. -f1)" -lt "$b_drain" ] ||
        die "phase 'observers' ran out of its ${b_drain}s budget: candump had not seen the stop frame ($(wc -l <"$tmp/capture.raw") frames so far)"
    sleep 0.2
done
kill "$cd_pid" 2>/dev/null || true
wait "$cd_pid" 2>/dev/null || true
grep -v " $stop_id#" "$tmp/capture.raw" >"$out/capture.log" || true
say "observers done $(since "$t")s after the run (python-can listener exit $al_rc)"

# wait_watching LOG PID: until the monitor PID says in LOG that its socket is open (60 s at most).
wait_watching() {
    local t0
    t0=$(now)
    until grep -q "^hil monitor: watching" "$1" 2>/dev/null; do
        kill -0 "$2" 2>/dev/null || die "hil monitor ended before it watched: $(tail -n 3 "$1")"
        [ "$(since "$t0" | cut -d. -f1)" -lt 60 ] || die "hil monitor did not open its socket within 60 s"
        sleep 0.1
    done
}

# end_monitor PID: a second for the last frames to reach it, then Ctrl-C; its exit code in
# $ended_rc (waited for here, in this shell: a subshell cannot wait for it).
end_monitor() {
    ended_rc=0
    sleep 1
    kill -INT "$1" 2>/dev/null || true
    wait "$1" || ended_rc=$?
}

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
# The real-time run's budget, measured here and now: this machine's own timer lateness under the
# loop's real-time set-up (`hil latency`, SCHED_FIFO 80 as root in here) and the round trips of the
# lockstep run over vcan0 that took longer than a real-time cycle allows (evaluate.py rt-budget).
say "hil latency --duration 3 (this machine's timer lateness, SCHED_FIFO as the run will have it)"
"$hil" latency --duration 3 --json "$out/latency.json" >"$out/latency.log" 2>&1 ||
    die "hil latency failed: $(tail -n 3 "$out/latency.log")"
read -r rt_watchdog rt_miss_budget rt_budget_why <<<"$("$py" "$here/evaluate.py" rt-budget \
    "$out/latency.json" "$out/lockstep" "$rt_seconds" "$SLACK")" ||
    die "evaluate.py rt-budget failed"
[ -n "$rt_miss_budget" ] || die "evaluate.py rt-budget printed no budget (see above)"
say "real-time budget: node watchdog $rt_watchdog cycles, at most $rt_miss_budget deadline misses ($rt_budget_why)"
printf '{"watchdog_cycles": %d, "deadline_misses_max": %d, "why": "%s"}\n' "$rt_watchdog" "$rt_miss_budget" \
    "$rt_budget_why" >"$out/realtime-budget.json"

# The live view, headless (no terminal in the VM), watches the real-time run from before its
# start to after its end (SIGINT ends it, as a user's Ctrl-C would; the phase's budget bounds it):
# `hil monitor` itself judges (exit 0: frames seen, the controller heard, none of the frames the
# bus delivered rejected; what its own socket dropped is counted, and placed, not judged).
say "hil monitor --iface $iface --headless-s $b_rt (during the real-time run)"
"$hil" monitor --iface "$iface" --headless-s "$b_rt" --screen "$out/monitor.txt" \
    >"$out/monitor.json" 2>"$out/monitor.log" &
mon_pid=$!
pids+=("$mon_pid")
wait_watching "$out/monitor.log" "$mon_pid"
say "hil run --iface $iface --controller $controller --timing realtime --duration $rt_seconds"
t=$(now)
set +e
run_phase realtime "$b_rt" "$out/realtime" \
    "$hil" run --iface "$iface" --controller "$controller" --timing realtime "${rt_args[@]}" \
    --duration "$rt_seconds" --watchdog-cycles "$rt_watchdog" --out "$out/realtime" >"$out/realtime.log" 2>&1
rt_rc=$?
set -e
rt_wall=$(since "$t")
say "real-time run: exit $rt_rc after ${rt_wall}s"
[ "$rt_rc" -eq 0 ] || tail -n 20 "$out/realtime.log" >&2
end_monitor "$mon_pid"
mon_rc=$ended_rc
say "headless monitor: exit $mon_rc: $(head -c 400 "$out/monitor.json")"
[ "$mon_rc" -eq 0 ] || tail -n 5 "$out/monitor.log" >&2

# --- the monitor's own gaps, made on purpose -----------------------------------------------------------
# The lockstep capture replayed onto vcan0 (canplayer) to a monitor with a 64 KiB receive buffer,
# stopped (SIGSTOP) through the middle part: the kernel drops what does not fit and marks the next
# frame with its count. Every frame must be either received and judged or counted as dropped, and
# none of those the bus delivered rejected (evaluate.py).
gap_parts="2000 20000 2000"
read -r g1 g2 g3 <<<"$gap_parts"
head -n $((g1 + g2 + g3)) "$out/capture.log" >"$tmp/gap.log"
sed -n "1,${g1}p" "$tmp/gap.log" >"$tmp/gap1.log"
sed -n "$((g1 + 1)),$((g1 + g2))p" "$tmp/gap.log" >"$tmp/gap2.log"
sed -n "$((g1 + g2 + 1)),\$p" "$tmp/gap.log" >"$tmp/gap3.log"
say "hil monitor --recv-buffer-kib 64, stopped while canplayer sends frames $((g1 + 1))..$((g1 + g2)) of $((g1 + g2 + g3))"
t=$(now)
"$hil" monitor --iface "$iface" --headless-s "$b_drain" --recv-buffer-kib 64 \
    >"$out/monitor-gap.json" 2>"$out/monitor-gap.log" &
gap_pid=$!
pids+=("$gap_pid")
wait_watching "$out/monitor-gap.log" "$gap_pid"
canplayer -t -g 1 -I "$tmp/gap1.log"
kill -STOP "$gap_pid"
canplayer -t -g 0 -I "$tmp/gap2.log"
kill -CONT "$gap_pid"
sleep 1
canplayer -t -g 1 -I "$tmp/gap3.log"
end_monitor "$gap_pid"
gap_rc=$ended_rc
printf '{"sent": %d, "stopped_for": [%d, %d], "monitor_rc": %d, "wall_s": %s}\n' "$((g1 + g2 + g3))" \
    "$((g1 + 1))" "$((g1 + g2))" "$gap_rc" "$(since "$t")" >"$out/monitor-gap-sent.json"
say "monitor with gaps: exit $gap_rc after $(since "$t")s: $(head -c 300 "$out/monitor-gap.json")"

rm -f "$out/phase"
printf '{"where": "%s", "realtime_s": %s, "inproc_rc": %d, "inproc_wall_s": %s, "lockstep_rc": %d, "lockstep_wall_s": %s, "alive_rc": %d, "realtime_rc": %d, "realtime_wall_s": %s, "monitor_rc": %d, "nproc": %d, "calib_wall_per_sim_s": %s, "budgets_s": {"inproc": %d, "lockstep": %d, "observers": %d, "realtime": %d}, "timed_out_phase": %s, "timed_out_reached_s": %s}\n' \
    "${VCAN_WHERE:-?}" "$rt_seconds" "$ip_rc" "$ip_wall" "$ls_rc" "$ls_wall" "$al_rc" "$rt_rc" "$rt_wall" "$mon_rc" "$(nproc)" \
    "$rate" "$b_inproc" "$b_lockstep" "$b_drain" "$b_rt" \
    "$([ -n "$timed_out" ] && printf '"%s"' "$timed_out" || echo null)" "${reached:-null}" >"$out/session.json"
