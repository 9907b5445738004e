#!/usr/bin/env bash
# tests/firmware/qemu-session.sh [SECONDS [SENSORS]]: the firmware in the loop.
#
# Runs the default scenario (compensation on, SECONDS long, default 5; SENSORS a sensor model for
# `hil run --sensors`, e.g. typical, default the scenario's: ideal) with the QEMU image of the
# firmware as the controller (`hil run --controller qemu`, lockstep), and the same scenario with
# the host SIL node on the in-process bus, then asks `hil check` (the verdict lives in
# host-hil/src/tools/check.rs, the thresholds in host-hil/src/run/acceptance.rs):
#   - the firmware answered every cycle (the run completed, no deadline misses, no rejected
#     frames, no faults: `--clean`);
#   - its TorqueCmd frames are byte-identical to the SIL node's, and so is trace.csv
#     (`--same-as`; the same f32 code, with every transcendental from the same place:
#     ctrl-core/src/real.rs);
#   - the acceptance thresholds on t >= 5 s when the run is long enough (10 s or more), λ > 0 always;
#   - for runs of 2 s or more, the firmware's step cost in its Status frames (`--step-cost`);
# and prints the firmware's instructions per control step (sensor frame in -> TorqueCmd queued)
# and the node's instructions per cycle (all node calls of a cycle), counted under QEMU's
# `-icount` at the shift `hil` uses (host-hil/src/bus/qemu.rs, `QemuOptions::default`).
# Needs target/firmware/qemu.elf (scripts/firmware-build) and qemu-system-arm.
set -euo pipefail
cd "$(dirname "$0")/../.."
secs=${1:-5}
sensors=()
if [ -n "${2:-}" ]; then sensors=(--sensors "$2"); fi
out=target/qemu-session
rm -rf "$out"
mkdir -p "$out"
[ -f target/firmware/qemu.elf ] || { echo "qemu-session: target/firmware/qemu.elf missing: run scripts/firmware-build" >&2; exit 1; }
command -v qemu-system-arm >/dev/null || { echo "qemu-session: qemu-system-arm missing: scripts/firmware-build installs it" >&2; exit 1; }
# A run that ends before the 5 s settled window measures nothing and `hil run` fails it, so a
# run shorter than 10 s states a window of its second half: `hil check` judges the settled
# thresholds only over windows of 5 s or more (check::MIN_SETTLED_WINDOW_S), so none are judged
# there, and the start transient never counts as settled.
settle=$(awk -v s="$secs" 'BEGIN{print (s >= 10) ? 5 : s / 2}')
cargo build --release -q -p host-hil
t0=$(date +%s)
./target/release/hil run --controller qemu --compensation on --duration "$secs" --settle "$settle" "${sensors[@]}" --out "$out/qemu" --quiet >/dev/null
t1=$(date +%s)
./target/release/hil run --compensation on --duration "$secs" --settle "$settle" "${sensors[@]}" --out "$out/inproc" --quiet >/dev/null
rc=0
# The firmware's Status frames carry its step cost once a 1000-step window is complete.
step_cost=()
if awk -v s="$secs" 'BEGIN{exit !(s >= 2)}'; then step_cost=(--step-cost); fi
# A single case writes into OUT/compensation_on.
./target/release/hil check "$out/qemu/compensation_on" --clean --same-as "$out/inproc/compensation_on" "${step_cost[@]}" || rc=$?
# What follows is information, not verdict: the firmware's own instruction counts.
python3 - "$out" "$secs" "$((t1 - t0))" "${2:-ideal}" <<'PY'
import json, sys
out, secs, wall, sensors = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
q = json.load(open(f"{out}/qemu/compensation_on/metrics.json"))
st = q.get("firmware_step", {})
cy = q.get("firmware_cycle", {})
print(f"QEMU firmware in the loop, {secs:.0f} s scenario, sensors {sensors}: {wall} s wall, "
      f"latency p50 {q['latency_p50_us']:.0f} us")
if st:
    last = st.get('last_step', 0)
    window = f"steps {last - st['steps'] + 1}-{last}" if last else f"{st['steps']} steps"
    print(f"firmware control step ({window}): mean {st['mean']} max {st['max']} {st['unit']} per step "
          f"(>= {st['mean']/170:.1f} us at 170 MHz, CPI 1; budget 20 us = 3400; {st.get('over_budget_3400', 0)} "
          f"of {st['steps']} steps over it), sensor frame in -> TorqueCmd queued")
run = q.get("firmware_step_run", {})
if run and run.get("windows", 0) > 1:
    print(f"firmware control step, whole run ({run['steps']} steps in {run['windows']} windows): mean {run['mean']:.0f} "
          f"max {run['max']} (window ending at step {run['max_window_last_step']}), {run['over_budget_3400']} steps over 3400")
if cy:
    print(f"firmware node work per cycle: mean {cy['mean']} max {cy['max']} {cy['unit']} per cycle "
          f"(>= {cy['mean']/170:.1f} us at 170 MHz, CPI 1): 4 sensor frames, step, deferred frames, ticks")
sc = q.get("controller_step_cost")
if sc:
    print(f"firmware control step from its Status frames (last window sent): mean {sc['mean_cycles']} "
          f"max {sc['max_cycles']}, {sc['over_budget']} over budget")
if secs >= 10:
    print(f"closed loop (t >= 5 s): pos_err_max {q['pos_err_max_m']:.3e} m, contact_force_err_rms {q['contact_force_err_rms_n']:.3f} N")
PY
exit "$rc"
