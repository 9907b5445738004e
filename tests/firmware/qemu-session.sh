#!/usr/bin/env bash
# tests/firmware/qemu-session.sh [SECONDS]: the firmware in the loop.
#
# Runs the default scenario (compensation on, SECONDS long, default 5) with the QEMU image of the
# firmware as the controller (`hil run --controller qemu`, lockstep), and the same scenario with
# the host SIL node on the in-process bus, then checks:
#   - the firmware answered every cycle (no deadline misses, no rejected frames, no faults);
#   - its TorqueCmd frames are byte-identical to the SIL node's, and so is trace.csv
#     (the same f32 code, with every transcendental from the same place: ctrl-core/src/real.rs);
#   - for runs of 10 s or more, the closed-loop thresholds on t >= 5 s;
#   - the firmware's Status frames carry its step cost (metrics.json controller_step_cost),
#     the SIL node's say "not available";
# and prints the firmware's instructions per control step (sensor frame in -> TorqueCmd queued)
# and the node's instructions per cycle (all node calls of a cycle), QEMU -icount shift=0.
# Needs target/firmware/qemu.elf (scripts/firmware-build) and qemu-system-arm.
set -euo pipefail
cd "$(dirname "$0")/../.."
secs=${1:-5}
out=target/qemu-session
rm -rf "$out"
mkdir -p "$out"
[ -f target/firmware/qemu.elf ] || { echo "qemu-session: target/firmware/qemu.elf missing: run scripts/firmware-build" >&2; exit 1; }
command -v qemu-system-arm >/dev/null || { echo "qemu-session: qemu-system-arm missing: scripts/firmware-build installs it" >&2; exit 1; }
cargo build --release -q -p host-hil
# A run that ends before the 5 s settled window measures nothing and `hil run` fails it: a
# short run states the window it has (the whole run; no thresholds are judged below 10 s).
settle=$(awk -v s="$secs" 'BEGIN{print (s > 5) ? 5 : 0}')
t0=$(date +%s)
./target/release/hil run --controller qemu --compensation on --duration "$secs" --settle "$settle" --out "$out/qemu" --quiet >/dev/null
t1=$(date +%s)
./target/release/hil run --compensation on --duration "$secs" --settle "$settle" --out "$out/inproc" --quiet >/dev/null
python3 - "$out" "$secs" "$((t1 - t0))" <<'PY'
import json, sys
out, secs, wall = sys.argv[1], float(sys.argv[2]), sys.argv[3]
q = json.load(open(f"{out}/qemu/metrics.json"))
s = json.load(open(f"{out}/inproc/metrics.json"))
bad = []
def cmds(p):
    return [w[2] for w in (l.split() for l in open(p)) if len(w) > 2 and w[2].startswith("110##")]
cq, cs = cmds(f"{out}/qemu/frames.log"), cmds(f"{out}/inproc/frames.log")
diff = sum(a != b for a, b in zip(cq, cs)) + abs(len(cq) - len(cs))
if diff: bad.append(f"{diff} of {len(cs)} TorqueCmd frames differ from the SIL node's")
if open(f"{out}/qemu/trace.csv").read() != open(f"{out}/inproc/trace.csv").read():
    bad.append("trace.csv differs from the SIL run")
if q.get("error"): bad.append("run error: " + q["error"])
if q["steps"] != round(secs * 1000): bad.append(f"steps {q['steps']}")
if q["deadline_misses"]: bad.append(f"deadline misses {q['deadline_misses']}")
if q["frames_rejected_total"]: bad.append(f"rejected frames {q['frames_rejected']}")
if q["controller_faults"]: bad.append(f"faults {q['controller_faults']}")
if q["lambda_min_n"] <= 0: bad.append(f"lambda_min_n {q['lambda_min_n']}")
# The step cost from the firmware's Status frames (what a host sees of a real board): present
# from the QEMU image once a window is complete, "not available" (null) from the SIL node.
sc = q.get("controller_step_cost")
if secs >= 2 and not sc: bad.append("no step cost in the firmware's Status frames")
if sc and not (0 < sc["mean_cycles"] <= sc["max_cycles"] and sc["over_budget"] <= 1000):
    bad.append(f"implausible Status step cost {sc}")
if s.get("controller_step_cost") is not None: bad.append("the SIL node reports a step cost")
if secs >= 10:
    for k, lim in [("pos_err_max_m", 1e-3), ("contact_force_err_rms_n", 0.1), ("contact_force_err_max_n", 1.0), ("internal_force_err_max_n", 1.0), ("constraint_residual_max_m", 1e-9)]:
        if q[k] > lim: bad.append(f"{k} {q[k]:.3e} > {lim}")
st = q.get("firmware_step", {})
cy = q.get("firmware_cycle", {})
print(f"QEMU firmware in the loop, {secs:.0f} s scenario: {wall} s wall, {len(cq)} torque commands "
      f"({'identical to' if not diff else 'DIFFERENT from'} the SIL node's), latency p50 {q['latency_p50_us']:.0f} us")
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
if sc:
    print(f"firmware control step from its Status frames (last window sent): mean {sc['mean_cycles']} "
          f"max {sc['max_cycles']}, {sc['over_budget']} over budget")
if cy:
    print(f"firmware node work per cycle: mean {cy['mean']} max {cy['max']} {cy['unit']} per cycle "
          f"(>= {cy['mean']/170:.1f} us at 170 MHz, CPI 1): 4 sensor frames, step, deferred frames, ticks")
if secs >= 10:
    print(f"closed loop (t >= 5 s): pos_err_max {q['pos_err_max_m']:.3e} m, contact_force_err_rms {q['contact_force_err_rms_n']:.3f} N")
for b in bad: print("FAIL:", b)
sys.exit(1 if bad else 0)
PY
