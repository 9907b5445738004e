#!/usr/bin/env bash
# tests/vcan/echo-check.sh BIN_DIR [N]: runs where vcan0 exists (inside tests/vcan/vm.sh).
# Proves the SocketCAN transport: `can_echo serve` and `can_echo ping` exchange N CAN FD frames of
# every legal length as two processes through SocketCanBus, while candump (can-utils) records vcan0;
# the capture must hold exactly the frames exchanged, all CAN FD with BRS.
set -euo pipefail
VCAN_TAG=echo-check
# shellcheck source=tests/vcan/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
bin=${1:?usage: echo-check.sh BIN_DIR [N]}
n=${2:-200}
iface=${VCAN_IFACE:-vcan0}
out=${VCAN_OUT:?VCAN_OUT is not set (run me through tests/vcan/vm.sh)}
echo_bin=$bin/examples/can_echo
[ -x "$echo_bin" ] || die "$echo_bin missing: cargo build --release -p host-hil --example can_echo"

cap=$(mktemp)
pids=()
# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
    local p
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    rm -f "$cap"
}
trap cleanup EXIT

# candump, line-buffered, with a big receive queue. It must be listening before the first ping
# (under TCG it can take seconds to start): probe frames (0x7FC) until one shows in the capture.
# After the exchange a marker frame (0x7FD) shows that everything before it is through. Neither id
# is part of the protocol; 0x7FF is the session's own stop frame, so it is not used here.
stdbuf -oL candump -L -r 8388608 "$iface" >"$cap" &
cd_pid=$!
pids+=("$cd_pid")
await_in_capture() {
    local id=$1 what=$2 probe=$3 t0
    t0=$(date +%s)
    until grep -q " $id##" "$cap"; do
        kill -0 "$cd_pid" 2>/dev/null || die "candump exited before $what"
        [ $(($(date +%s) - t0)) -lt 60 ] || die "candump did not see $what within 60 s"
        [ "$probe" = yes ] && cansend "$iface" "$id##100"
        sleep 0.2
    done
}
await_in_capture 7FC "a probe frame (not listening?)" yes
"$echo_bin" serve "$iface" "$n" &
pids+=("$!")
srv=$!
"$echo_bin" ping "$iface" "$n" || die "can_echo ping failed"
wait "$srv" || die "can_echo serve failed"
cansend "$iface" 7FD##100
await_in_capture 7FD "the end marker" no
kill "$cd_pid" 2>/dev/null || true
wait "$cd_pid" 2>/dev/null || true
cp "$cap" "$out/echo-candump.log"

frames=$(wc -l <"$cap")
fd_brs=$(grep -c '^([0-9.]*) [^ ]* [0-9A-F]\{3\}##[15]' "$cap" || true)
# Handshake: at least one HELLO (310) and one READY (311); then n pings (321) and n answers (322).
pings=$(grep -c ' 321##' "$cap" || true)
pongs=$(grep -c ' 322##' "$cap" || true)
say "candump saw $frames frames: $pings pings, $pongs answers, $fd_brs of them CAN FD with BRS"
{ [ "$pings" -eq "$n" ] && [ "$pongs" -eq "$n" ]; } || die "candump saw $pings pings and $pongs answers, want $n each"
[ "$fd_brs" -eq "$frames" ] || die "only $fd_brs of $frames frames are CAN FD with BRS"
say "ok"
