#!/usr/bin/env bash
# tests/vcan/run.sh: the two-process HIL session over a real kernel vcan0, judged by independent observers.
#
#   tests/vcan/run.sh [--mode auto|host|vm] [--out DIR]
#
# 1. Builds `hil` and the can_echo example in release, installs what is missing (can-utils; cantools
#    and python-can from PyPI; for the VM qemu-system-x86, busybox-static and Debian's kernel).
# 2. Runs the default scenario on the in-process bus on this host (for information: libm results
#    depend on the CPU, so the reference that counts is run next to the vcan0 runs, in the VM).
# 3. Where vcan0 exists (this host if its kernel has AF_CAN and vcan, otherwise a throwaway QEMU VM
#    booted by tests/vcan/vm.sh): a transport self-test (can_echo through SocketCanBus, two processes),
#    the in-process reference run, then `hil run --iface vcan0 --controller sil --timing lockstep` with candump -L recording vcan0
#    and a python-can listener checking the alive counters, then a 6 s `--timing realtime` run. Each
#    phase in there has a wall-time budget scaled from a speed measured when the VM is up
#    (session.sh); a phase that runs out is named with how far it got.
# 4. tests/vcan/evaluate.py: `cantools decode` of the capture with can-protocol/protocol.dbc, frame
#    count vs metrics.json, alive counters, closed-loop thresholds, trace.csv over vcan0 byte-identical to
#    the in-process one; prints the summary. Exit 0 only when all hold.
# Results stay in DIR (default target/vcan). Environment: VCAN_MODE, VCAN_TIMEOUT (the whole VM, a
# backstop behind the phases' own budgets, default 1800 s), VCAN_HIL_ARGS (default "--compensation on
# --duration 6 --quiet": byte identity shows in 5 s, the 6th is the settled window t >= 5 s the
# thresholds judge), VCAN_RT_SECONDS (6),
# VCAN_REQUIRE_SESSION=1 (fail instead of skipping when `hil run` has no --iface yet).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
VCAN_TAG=vcan
# shellcheck source=tests/vcan/lib.sh
. "$here/lib.sh"

mode=${VCAN_MODE:-auto}
out=${VCAN_RESULTS:-$root/target/vcan}
while [ $# -gt 0 ]; do
    case "$1" in
    --mode) mode=${2:?--mode needs auto, host or vm} && shift 2 ;;
    --out) out=${2:?--out needs a directory} && shift 2 ;;
    -h | --help) sed -n '2,/^set -euo/{/^set/d;s/^# \{0,1\}//;p}' "$0" && exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
    esac
done
export VCAN_HIL_ARGS=${VCAN_HIL_ARGS:---compensation on --duration 6 --quiet}
export VCAN_RT_SECONDS=${VCAN_RT_SECONDS:-6}
vm_timeout=${VCAN_TIMEOUT:-1800}
read -r -a hil_args <<<"$VCAN_HIL_ARGS"
t_start=$(date +%s.%N)
elapsed() { awk -v a="$t_start" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}'; }

# --- prerequisites ------------------------------------------------------------------------------------
command -v cargo >/dev/null 2>&1 || die "cargo not found"
ensure_apt can-utils
ensure_pip cantools:cantools can:python-can
py=$(python_exe)
export VCAN_PY=$py

say "building hil and can_echo (release)"
(cd "$root" && cargo build --release --quiet -p host-hil --bin hil --example can_echo) ||
    die "cargo build --release -p host-hil failed"
target=$(cd "$root" && cargo metadata --no-deps --format-version 1 |
    "$py" -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
bin=$target/release
# VCAN_HIL: another `hil` binary (a prebuilt one, or a stand-in when testing this script).
hil=${VCAN_HIL:-$bin/hil}
[ -x "$hil" ] || die "$hil was not built"

mkdir -p "$out"
out=$(cd "$out" && pwd -P)
rm -rf "${out:?}/inproc" "${out:?}/run"
mkdir -p "$out/run"

if ! "$hil" run --help 2>&1 | grep -q -- '--iface'; then
    msg="\`hil run\` has no --iface option yet: running only the transport self-test over vcan0"
    [ "${VCAN_REQUIRE_SESSION:-0}" = 1 ] && die "$msg (VCAN_REQUIRE_SESSION=1)"
    say "SKIPPED the HIL session: $msg"
    "$here/vm.sh" --mode "$mode" --out "$out/run" --timeout "$vm_timeout" \
        "$here/echo-check.sh" "$bin" 200 || die "the transport self-test over vcan0 failed"
    say "transport self-test passed; session skipped; $(elapsed)s"
    exit 0
fi

# --- reference: the same scenario on the in-process bus -------------------------------------------------
"$py" "$here/evaluate.py" spec "$root/can-protocol/protocol.dbc" "$out/run/frames-spec.json" ||
    die "cannot read can-protocol/protocol.dbc with cantools"
say "in-process run on this host: hil run ${hil_args[*]} --out $out/inproc"
t=$(date +%s)
"$hil" run "${hil_args[@]}" --out "$out/inproc" >"$out/inproc.log" 2>&1 || {
    tail -n 20 "$out/inproc.log" >&2
    die "the in-process run on this host failed (log: $out/inproc.log)"
}
say "in-process run on this host done in $(($(date +%s) - t))s"

# --- vcan0: self-test, lockstep session with observers, real-time run ------------------------------------
set +e
"$here/vm.sh" --mode "$mode" --out "$out/run" --timeout "$vm_timeout" \
    "$here/session.sh" "$hil" "$out/run/frames-spec.json" "$bin"
vm_rc=$?
set -e
if [ "$vm_rc" -ne 0 ]; then
    # session.sh keeps the phase it is in in run/phase (written through to the host at once).
    [ -f "$out/run/phase" ] && say "the session stopped during phase: $(cat "$out/run/phase")"
    die "the session over vcan0 did not complete (exit $vm_rc; see above; files in $out/run)"
fi

# --- verdict ------------------------------------------------------------------------------------------
boot=$(cat "$out/run/vm-boot-seconds" 2>/dev/null || true)
rc=0
"$py" "$here/evaluate.py" check --hil "$hil" --dbc "$root/can-protocol/protocol.dbc" --run "$out/run" \
    --inproc "$out/run/inproc" --host-inproc "$out/inproc" --boot "$boot" --wall "$(elapsed)" || rc=$?
say "results in $out"
exit "$rc"
