#!/usr/bin/env bash
# tests/firmware/profile-step.sh [SECONDS]: where the firmware's instructions go.
#
# Runs the default scenario (compensation on, SECONDS long, default 0.3) with the QEMU image as
# the controller while QEMU logs every executed instruction (-singlestep -d exec,nochain), then
# attributes them to functions (tests/firmware/step_profile.py): per measured control step (what
# the firmware's `step mean=...` line counts) and per cycle over the whole session.
# The trace is about 30 000 lines per simulated millisecond (~3 MB): 0.3 s is ~1 GB in /tmp.
# Needs target/firmware/qemu.elf (scripts/firmware-build), qemu-system-arm and llvm-symbolizer
# (apt: llvm). PROFILE_TRACE=path keeps the trace there.
# A later window (steady state rather than the smooth start): PROFILE_AFTER_WALL_S=W
# PROFILE_FOR_WALL_S=F trace only from W to W+F seconds of wall time (through QEMU's monitor,
# `log exec,nochain` / `log none`); with -singlestep QEMU runs ~35 steps per wall second here,
# so e.g. SECONDS=6, W=12, F=5 traces ~200 steps from about t = 1.5 s.
# Extra arguments after SECONDS go to step_profile.py (e.g. --top 60, --callers memcpy).
set -euo pipefail
cd "$(dirname "$0")/../.."
secs=${1:-0.3}
shift || true
[ -f target/firmware/qemu.elf ] || { echo "profile-step: target/firmware/qemu.elf missing: run scripts/firmware-build" >&2; exit 1; }
for t in qemu-system-arm llvm-symbolizer llvm-nm; do
    command -v "$t" >/dev/null || { echo "profile-step: $t missing (apt: qemu-system-arm, llvm)" >&2; exit 1; }
done
out=$(mktemp -d /tmp/fw-profile.XXXXXX)
if [ -n "${PROFILE_TRACE:-}" ]; then
    trace=$PROFILE_TRACE   # kept, for more step_profile.py runs
    trap 'rm -rf "$out"' EXIT
else
    trace=$(mktemp /tmp/fw-trace.XXXXXX)
    trap 'rm -rf "$trace" "$out"' EXIT
fi
cargo build --release -q -p host-hil
if [ -n "${PROFILE_AFTER_WALL_S:-}" ]; then
    mon="$out/monitor.sock"
    ./target/release/hil run --controller qemu --compensation on --duration "$secs" --settle 0 --out "$out" --quiet \
        --qemu-arg=-singlestep --qemu-arg=-monitor --qemu-arg="unix:$mon,server,nowait" \
        --qemu-arg=-D --qemu-arg="$trace" >/dev/null &
    hil=$!
    sleep "$PROFILE_AFTER_WALL_S"
    python3 - "$mon" "${PROFILE_FOR_WALL_S:-3}" <<'PY'
import socket, sys, time
s = socket.socket(socket.AF_UNIX)
s.connect(sys.argv[1])
time.sleep(0.2)
s.send(b"log exec,nochain\n")
time.sleep(float(sys.argv[2]))
s.send(b"log none\n")
time.sleep(0.2)
PY
    wait "$hil"
else
    ./target/release/hil run --controller qemu --compensation on --duration "$secs" --settle 0 --out "$out" --quiet \
        --qemu-arg=-singlestep --qemu-arg=-d --qemu-arg=exec,nochain --qemu-arg=-D --qemu-arg="$trace" >/dev/null
fi
python3 tests/firmware/step_profile.py "$trace" target/firmware/qemu.elf "$@"
# The firmware's own TIMER0 figure of the same run (whole 1000-step windows only), to compare.
python3 - "$out/compensation_on/metrics.json" <<'PY'
import json, sys
try:
    m = json.load(open(sys.argv[1]))
except (OSError, ValueError):
    sys.exit(0)
r = m.get("firmware_step_run")
if r:
    print(f"firmware's own count (TIMER0 under -icount, {r['steps']} steps): mean {r['mean']:.0f} max {r['max']}")
PY
