#!/usr/bin/env python3
"""Host side of tests/vcan/run.sh.

  evaluate.py spec DBC OUT.json
      The frame table the python-can listener needs (id -> name, cyclic), from the DBC via cantools.
  evaluate.py check --hil HIL --dbc DBC --run DIR --inproc DIR [--host-inproc DIR] [--boot S] [--wall S]
      Judges a session that tests/vcan/session.sh left in DIR (see there) against the in-process run in
      --inproc, prints the summary and exits 0 only when every criterion holds:
        - `cantools decode` (the CLI) decodes every frame of the candump capture with the DBC;
        - the capture is complete (candump reported no drops) and its frame count equals metrics.json's;
        - the python-can listener saw every cyclic frame's alive counter advance without gaps;
        - `hil check` (the acceptance thresholds, defined in host-hil) passes the lockstep run;
        - the lockstep trace.csv over vcan0 is byte-identical to the in-process one (--inproc, run on
          the same machine as the vcan0 runs: glibc's libm picks FMA or SSE2 code by CPU, and the last
          bits differ between the two).
        - the real-time run's plant and SIL node under SCHED_FIFO (set inside the VM), no more
          deadline misses than the budget measured there (realtime-budget.json), and the run
          completed, unless that budget is half the run's cycles or more (the machine measured
          that it cannot keep a 1 kHz loop: TCG).
  evaluate.py rt-budget LATENCY.json LOCKSTEP_DIR RT_SECONDS SLACK   (the --out of the lockstep run)
      The real-time run's budget from what this machine showed just before: prints the node's
      watchdog in cycles (SLACK x the longest timer lateness `hil latency` measured, at least the
      default 5), the deadline misses allowed (SLACK x the cycles the run would lose to late
      wake-ups and to round trips longer than a real-time cycle allows in the lockstep run over
      vcan0, plus SLACK) and why.
"""
import argparse
import json
import math
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

# Where metrics.json keeps the numbers this script reads, first match wins (dotted paths, regex).
FRAMES_KEYS = [r"frames_total", r"frames\.total", r"frame_counts?\.total", r"total_frames",
               r"frames_on_bus", r"bus_frames(_total)?", r"frames"]
MISS_KEYS = [r"deadline_misses(_total)?", r"(.*\.)?deadline_miss(es)?(_total|\.total)?", r".*deadline_miss.*"]
P50_KEYS = [r"(.*\.)?(latency|rtt|round_trip)[a-z_]*p50[a-z_]*", r".*(latency|rtt|round_trip).*p50.*"]
P99_KEYS = [r"(.*\.)?(latency|rtt|round_trip)[a-z_]*p99[a-z_]*", r".*(latency|rtt|round_trip).*p99.*"]


def flatten(obj, prefix=""):
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = obj
    return out


def find(flat, patterns):
    for pat in patterns:
        for k, v in flat.items():
            if re.fullmatch(pat, k) and isinstance(v, (int, float)) and not isinstance(v, bool):
                return k, v
    return None, None


def fmt(x):
    """A measured figure as people read it: three significant digits, or '-' when absent."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return "-"
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


def load_json(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        return {"__error__": f"{path}: {e}"}


def cmd_spec(a):
    import cantools

    db = cantools.database.load_file(a.dbc)
    spec = {}
    for m in db.messages:
        send_type = m.dbc.attributes.get("GenMsgSendType") if m.dbc else None
        # Enum attributes: value is the index ("Cyclic" = 0) or the name, depending on the version.
        v = send_type.value if send_type is not None else 0
        cyclic = v in (0, "Cyclic") or (m.cycle_time or 0) > 0
        spec[str(m.frame_id)] = {"name": m.name, "length": m.length, "cyclic": bool(cyclic)}
    Path(a.out).write_text(json.dumps(spec, indent=1))
    return 0


def decode_capture(dbc, capture_lines):
    """Runs `cantools decode` on the capture; returns (decoded, failures[list of lines])."""
    p = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", dbc],
                       input="".join(capture_lines), capture_output=True, text=True)
    if p.returncode != 0:
        return 0, [f"cantools decode failed ({p.returncode}): {p.stderr.strip()[-500:]}"]
    ok, bad = 0, []
    for line in p.stdout.splitlines():
        if re.search(r" :: [A-Za-z_][A-Za-z0-9_]*\(", line):
            ok += 1
        else:
            bad.append(line)
    return ok, bad


def capture_ids(lines):
    ids = Counter()
    for line in lines:
        m = re.match(r"^\(\S+\)\s+\S+\s+([0-9A-Fa-f]+)#", line)
        if m:
            ids[int(m.group(1), 16)] += 1
    return ids


def capture_counter_gaps(lines):
    """Alive-counter steps other than +1 per identifier in the capture (second opinion)."""
    last, bad = {}, Counter()
    for line in lines:
        m = re.match(r"^\(\S+\)\s+\S+\s+([0-9A-Fa-f]+)##?[0-9A-Fa-f]?([0-9A-Fa-f]*)", line)
        if not m or len(m.group(2)) < 4:
            continue
        fid, c = int(m.group(1), 16), int(m.group(2)[2:4], 16)
        if fid in last and (c - last[fid]) & 0xFF != 1:
            bad[fid] += 1
        last[fid] = c
    return bad


def case(d):
    """The case folder of a `hil run --out D`: D/compensation_on, or D/compensation_off when only
    that case ran (every case of `hil run` writes into its own folder)."""
    d = Path(d)
    for c in ("compensation_on", "compensation_off"):
        if (d / c).is_dir():
            return d / c
    return d / "compensation_on"


def last_log_line(run, phase, session):
    """"; LAST LINE" of run/PHASE.log when the phase's exit code (PHASE_rc) is set and not 0."""
    if session.get(f"{phase}_rc") in (0, None):
        return ""
    log = run / f"{phase}.log"
    tail = log.read_text().strip().splitlines()[-1:] if log.exists() else []
    return f"; {tail[0][:160]}" if tail else ""


def cmd_check(a):
    run, inproc = Path(a.run), case(a.inproc)
    results = []  # (name, ok, detail)

    def crit(name, ok, detail):
        results.append((name, bool(ok), detail))

    session = load_json(run / "session.json")
    lock = load_json(case(run / "lockstep") / "metrics.json")
    rt = load_json(case(run / "realtime") / "metrics.json")
    lflat, rflat = flatten(lock), flatten(rt)

    crit("lockstep run over vcan0", session.get("lockstep_rc") == 0 and "__error__" not in lock,
         f"exit {session.get('lockstep_rc')}, {lock.get('__error__', 'metrics.json written')}")

    # Capture: complete, decodable, counted.
    raw = (run / "capture.log").read_text().splitlines(keepends=True) if (run / "capture.log").exists() else []
    drops = [ln for ln in raw if ln.startswith("DROPCOUNT")]
    frames = [ln for ln in raw if ln.startswith("(")]
    crit("candump capture complete", frames and not drops,
         f"{len(frames)} frames" + (f", candump reported drops: {drops[-1].strip()}" if drops else ""))
    ok, bad = decode_capture(a.dbc, frames) if frames else (0, ["empty capture"])
    crit("cantools decode of every captured frame", not bad and ok == len(frames),
         f"{ok}/{len(frames)} decoded" + (f"; first failures: {bad[:3]}" if bad else ""))
    key, n_metrics = find(lflat, FRAMES_KEYS)
    if key is None:
        crit("capture frame count = metrics.json", False,
             "metrics.json has no total frame count (looked for "
             f"{', '.join(FRAMES_KEYS)}); keys with 'frame': "
             f"{[k for k in lflat if 'frame' in k][:12]}")
    else:
        detail = f"capture {len(frames)}, metrics.json {key} = {n_metrics}"
        if len(frames) != n_metrics:
            logged = case(run / "lockstep") / "frames.log"
            if logged.exists():
                want = capture_ids(logged.read_text().splitlines())
                got = capture_ids(frames)
                diff = {f"0x{i:03X}": (got[i], want[i]) for i in sorted(set(want) | set(got)) if got[i] != want[i]}
                detail += f"; per id (capture, frames.log) where they differ: {diff}"
        crit("capture frame count = metrics.json", len(frames) == n_metrics, detail)

    alive = load_json(run / "alive.json")
    seen = alive.get("frames", 0) + sum(alive.get("unknown_ids", {}).values())
    if frames and not drops and seen < len(frames):
        alive["ok"] = False
        alive.setdefault("problems", []).insert(
            0, f"the listener saw only {seen} of the {len(frames)} frames candump captured: it fell behind "
               "and its socket queue overflowed (an observer overload, not frames lost on the bus)")
    crit("python-can: alive counters of cyclic frames without gaps", alive.get("ok") is True,
         f"{alive.get('cyclic_frames', '?')} cyclic frames, {alive.get('cyclic_gaps_or_repeats', '?')} gaps/repeats"
         + (f", unknown ids {alive['unknown_ids']}" if alive.get("unknown_ids") else "")
         + (f"; {alive['problems'][:3]}" if alive.get("problems") else "")
         + (f"; {alive['__error__']}" if "__error__" in alive else ""))

    cap_gaps = capture_counter_gaps(frames)

    # Closed loop: the verdict is `hil check` (the thresholds are defined once, in host-hil).
    p = subprocess.run([a.hil, "check", str(case(run / "lockstep"))], capture_output=True, text=True)
    lines = p.stdout.splitlines()
    failed = [ln.strip()[6:] for ln in lines if ln.strip().startswith("FAIL ")]
    detail = "; ".join(" ".join(f.split()) for f in failed) or (lines[-1] if lines else p.stderr.strip()[-300:])
    crit("closed-loop thresholds (hil check of the lockstep run over vcan0)", p.returncode == 0, detail)

    # Transport must not change the result.
    t_can, t_mem = case(run / "lockstep") / "trace.csv", inproc / "trace.csv"
    if t_can.exists() and t_mem.exists():
        same = t_can.read_bytes() == t_mem.read_bytes()
        detail = f"{t_can.stat().st_size} bytes, " + ("identical" if same else "DIFFERENT")
        if not same:
            for i, (x, y) in enumerate(zip(t_can.read_text().splitlines(), t_mem.read_text().splitlines())):
                if x != y:
                    detail += f"; first difference at line {i + 1}: vcan {x[:80]!r} / in-process {y[:80]!r}"
                    break
        crit("trace.csv over vcan0 == in-process", same, detail)
    else:
        crit("trace.csv over vcan0 == in-process", False, f"missing: {[str(p) for p in (t_can, t_mem) if not p.exists()]}")

    host_line = None
    if a.host_inproc:
        t_host = case(a.host_inproc) / "trace.csv"
        if t_host.exists() and t_mem.exists():
            host_line = ("identical" if t_host.read_bytes() == t_mem.read_bytes() else
                         "different (expected when the VM's CPU model differs: libm FMA vs SSE2 paths)")

    # The live view, headless, on the real-time run: its verdict is hil's exit code (frames seen,
    # the controller heard, no frame the bus delivered rejected; frames its own socket dropped
    # while it waited for the CPU are counted and shown, and judged in the gap check below).
    mon = load_json(run / "monitor.json")
    mon_detail = (f"exit {session.get('monitor_rc')}; {mon.get('frames')} frames received, "
                  f"{mon.get('socket_dropped')} dropped by its socket ({mon.get('unjudged_after_gap')} "
                  f"after the gaps not judged), state {mon.get('state')}, rejects {mon.get('rejects')}, "
                  f"{mon.get('redraws')} redraws, plotted u {mon.get('plotted_points', {}).get('u')}, "
                  f"watched {fmt(mon.get('watched_s'))} s"
                  if "__error__" not in mon else f"exit {session.get('monitor_rc')}; {mon['__error__']}")
    mon_detail += last_log_line(run, "monitor", session)
    crit("hil monitor --headless-s on vcan0 (real-time run)", session.get("monitor_rc") == 0, mon_detail)

    # The monitor's own gaps, made on purpose (stopped while the capture was replayed): every
    # frame sent is either received and judged or counted as dropped by its socket, and none of
    # those the bus delivered is rejected.
    gap, sent = load_json(run / "monitor-gap.json"), load_json(run / "monitor-gap-sent.json")
    gap_name = "hil monitor: its own gaps counted and placed (stopped, 64 KiB buffer)"
    if "__error__" in gap or "__error__" in sent:
        crit(gap_name, False, gap.get("__error__") or sent.get("__error__"))
    else:
        got, dropped, n = gap.get("frames", 0), gap.get("socket_dropped", 0), sent.get("sent")
        gap_ok = (sent.get("monitor_rc") == 0 and dropped > 0 and got + dropped == n
                  and not gap.get("rejects"))
        crit(gap_name, gap_ok,
             f"exit {sent.get('monitor_rc')}; sent {n}, received {got} + dropped {dropped} = {got + dropped}; "
             f"rejects {gap.get('rejects')}; {gap.get('unjudged_after_gap')} after the gaps not judged")

    # Real time: completed, under SCHED_FIFO (plant in metrics.json; the SIL node says it on its
    # stderr, which is the run's log), misses within the budget measured in the VM before it.
    budget = load_json(run / "realtime-budget.json")
    misses = rt.get("deadline_misses")
    plant = ((rt.get("scheduling") or {}).get("plant") or {}).get("policy")
    rt_log = (run / "realtime.log").read_text(errors="replace") if (run / "realtime.log").exists() else ""
    node_fifo = "hil controller: scheduling SCHED_FIFO" in rt_log
    wake = rt.get("wake_lateness") or {}
    # Completion is asked only of a machine that measured itself able to keep a 1 kHz loop
    # before the run (TCG emulates ~10x slower than the host); the scheduling and the misses
    # within the budget are asked always. Two measurements say it cannot:
    # - a budget of at least half the run's cycles (timer lateness, slow round trips);
    # - the in-process calibration run (plant and controller on one thread, no bus) taking a
    #   second of wall time or more per simulated second: then the plant and the node, one
    #   after the other in each cycle, need more than the cycle (the run behind it: docs/vcan.md).
    rt_cycles = round(float(session.get("realtime_s") or 0) * 1000)
    calib = session.get("calib_wall_per_sim_s")
    calib = float(calib) if isinstance(calib, (int, float)) else None
    too_slow = calib is None or calib >= 1.0
    keeps_up = (budget.get("deadline_misses_max", rt_cycles) < rt_cycles / 2) and not too_slow
    completed = session.get("realtime_rc") == 0 and rt.get("completed") is True
    rt_ok = ((completed or not keeps_up) and plant == "SCHED_FIFO" and node_fifo
             and misses is not None and misses <= budget.get("deadline_misses_max", -1))
    rt_line = (f"exit {session.get('realtime_rc')}, {session.get('realtime_wall_s')} s wall; plant {plant}, "
               f"SIL node {'SCHED_FIFO' if node_fifo else 'not SCHED_FIFO'}; deadline misses {misses} "
               f"(budget {budget.get('deadline_misses_max')}, watchdog {budget.get('watchdog_cycles')} cycles: "
               f"{budget.get('why', budget.get('__error__'))}); wake-up lateness p50 {fmt(wake.get('p50_us'))} "
               f"p99 {fmt(wake.get('p99_us'))} max {fmt(wake.get('max_us'))} us; round trip p50 "
               f"{fmt(rt.get('latency_p50_us'))} p99 {fmt(rt.get('latency_p99_us'))} us"
               if "__error__" not in rt else f"exit {session.get('realtime_rc')}; {rt['__error__']}")
    if too_slow:
        rt_line += (f"; completion not asked: in-process the plant and the controller took {fmt(calib)} s "
                    "of wall time per simulated second here (a 1 kHz loop needs less than 1), "
                    "this machine cannot keep a 1 kHz loop")
    elif not keeps_up:
        rt_line += ("; completion not asked: the budget measured here exceeds half the run's "
                    f"{rt_cycles} cycles, this machine cannot keep a 1 kHz loop")
    if rt.get("stop_cause"):
        rt_line += f"; stopped: {rt['stop_cause']}"
    rt_line += last_log_line(run, "realtime", session)
    crit(f"real-time run ({session.get('realtime_s', '?')} s, 1 kHz, SCHED_FIFO in the VM)", rt_ok, rt_line)

    width = max(len(r[0]) for r in results)
    print()
    print("=" * 100)
    print(f"vcan HIL session ({session.get('where', '?')}, {session.get('nproc', '?')} CPUs in it)")
    for name, good, detail in results:
        print(f"  {'PASS' if good else 'FAIL'}  {name:<{width}}  {detail}")
    print(f"  info  {'alive counters in the capture':<{width}}  "
          + ("no gaps or repeats" if not cap_gaps else
             "gaps/repeats: " + ", ".join(f"0x{i:03X}: {n}" for i, n in sorted(cap_gaps.items()))))
    if host_line:
        print(f"  info  {'in-process trace.csv, host vs VM':<{width}}  {host_line}")
    print(f"  info  {'wall time':<{width}}  lockstep {session.get('lockstep_wall_s')} s, "
          f"VM boot to vcan0 {a.boot or '-'} s, whole session {a.wall or '?'} s")
    n_fail = sum(1 for r in results if not r[1])
    print("=" * 100)
    print(f"vcan: {len(results) - n_fail} passed, {n_fail} failed")
    return 0 if n_fail == 0 else 1


def cmd_rt_budget(a):
    lat = json.loads(Path(a.latency).read_text())["wake_lateness"]
    lock = load_json(case(a.lockstep) / "metrics.json")
    slack, cycles = float(a.slack), round(float(a.rt_seconds) * 1000)
    max_ms = (lat.get("max_us") or 0) / 1000
    watchdog = max(5, math.ceil(slack * max_ms))
    late = lat["late_over_half_cycle"] / max(1, lat["cycles"])
    over = lock.get("latency_over_deadline_frac")
    over = 0.0 if over is None else over
    misses = math.ceil(slack * (late + over) * cycles + slack)
    why = (f"timer lateness max {max_ms:.2f} ms, {100 * late:.2f} % of wake-ups late by > 0.5 ms; "
           f"{100 * over:.2f} % of lockstep round trips over 0.9 ms; slack {slack:g}")
    print(watchdog, misses, why)
    return 0


def main():
    ap = argparse.ArgumentParser(description="host side of tests/vcan/run.sh")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("spec")
    s.add_argument("dbc")
    s.add_argument("out")
    c = sub.add_parser("check")
    c.add_argument("--hil", required=True, help="the hil binary whose `hil check` judges the run")
    c.add_argument("--dbc", required=True)
    c.add_argument("--run", required=True)
    c.add_argument("--inproc", required=True)
    c.add_argument("--host-inproc", default="")
    c.add_argument("--boot", default="")
    c.add_argument("--wall", default="")
    b = sub.add_parser("rt-budget")
    b.add_argument("latency")
    b.add_argument("lockstep")
    b.add_argument("rt_seconds")
    b.add_argument("slack")
    a = ap.parse_args()
    return {"spec": cmd_spec, "check": cmd_check, "rt-budget": cmd_rt_budget}[a.cmd](a)


if __name__ == "__main__":
    sys.exit(main())
