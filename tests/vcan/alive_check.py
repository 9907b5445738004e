#!/usr/bin/env python3
"""Live observer on a SocketCAN interface (python-can): checks that every frame's alive counter
(byte 1, 8 bits, +1 per frame of the same identifier, wrapping 255 -> 0; see docs/protocol.md)
advances without gaps, from the first frame seen of each identifier until a stop frame arrives.

Usage: alive_check.py --iface vcan0 --spec frames.json --ready FILE --out alive.json
  --spec   {"<id>": {"name": ..., "cyclic": true|false}, ...} (made from protocol.dbc by evaluate.py)
  --ready  created once the socket is bound (start the traffic after it exists)
  --go     wait for this file before binding the socket (python-can's import, slow under TCG, meanwhile)
  --stop-id  identifier that ends the observation (default 0x7FF, not part of the protocol)
Exit code: 0 no gap, repeat or unknown identifier in cyclic frames; 1 otherwise; 2 on setup errors.
"""
import argparse
import json
import os
import socket
import sys
import time

import can


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iface", default="vcan0")
    ap.add_argument("--spec", required=True)
    ap.add_argument("--ready", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--stop-id", type=lambda s: int(s, 0), default=0x7FF)
    ap.add_argument("--max-seconds", type=float, default=900.0)
    ap.add_argument("--go", help="wait for this file before binding (imports done meanwhile)")
    a = ap.parse_args()

    if a.go:
        t_go = time.monotonic() + a.max_seconds
        while not os.path.exists(a.go):
            if time.monotonic() > t_go:
                print(f"alive_check: {a.go} did not appear", file=sys.stderr)
                return 2
            time.sleep(0.05)
    with open(a.spec) as f:
        spec = {int(k): v for k, v in json.load(f).items()}
    try:
        bus = can.Bus(interface="socketcan", channel=a.iface, fd=True, receive_own_messages=False)
    except Exception as e:  # noqa: BLE001 - any failure here is a setup error
        print(f"alive_check: cannot open {a.iface}: {e}", file=sys.stderr)
        return 2
    # A deep receive queue: this observer may lag behind the session for a while.
    for opt in (getattr(socket, "SO_RCVBUFFORCE", 33), socket.SO_RCVBUF):
        try:
            bus.socket.setsockopt(socket.SOL_SOCKET, opt, 256 << 20)
            break
        except OSError:
            continue
    open(a.ready, "w").close()

    last = {}  # id -> last counter
    per_id = {}  # id -> {"frames", "gaps", "repeats", "lost"}
    problems = []
    unknown = {}
    non_fd = 0
    t_end = time.monotonic() + a.max_seconds
    stopped = False
    while time.monotonic() < t_end:
        msg = bus.recv(timeout=1.0)
        if msg is None:
            continue
        fid = msg.arbitration_id
        if fid == a.stop_id and not msg.is_extended_id:
            stopped = True
            break
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        if fid not in spec or msg.is_extended_id:
            unknown[fid] = unknown.get(fid, 0) + 1
            continue
        if not msg.is_fd or not msg.bitrate_switch:
            non_fd += 1
        st = per_id.setdefault(fid, {"frames": 0, "gaps": 0, "repeats": 0, "lost": 0})
        st["frames"] += 1
        if len(msg.data) < 2:
            problems.append(f"{spec[fid]['name']}: frame of {len(msg.data)} bytes has no alive counter")
            continue
        c = msg.data[1]
        if fid in last:
            step = (c - last[fid]) & 0xFF
            if step == 0:
                st["repeats"] += 1
            elif step != 1:
                st["gaps"] += 1
                st["lost"] += step - 1
                if len(problems) < 20:
                    problems.append(
                        f"{spec[fid]['name']} (0x{fid:03X}): counter {last[fid]} -> {c} "
                        f"after {st['frames']} frames"
                    )
        last[fid] = c
    bus.shutdown()

    cyc_bad = sum(
        st["gaps"] + st["repeats"] for fid, st in per_id.items() if spec[fid].get("cyclic")
    )
    all_bad = sum(st["gaps"] + st["repeats"] for st in per_id.values())
    cyclic_frames = sum(st["frames"] for fid, st in per_id.items() if spec[fid].get("cyclic"))
    result = {
        "stopped_by_stop_frame": stopped,
        "frames": sum(st["frames"] for st in per_id.values()),
        "cyclic_frames": cyclic_frames,
        "cyclic_gaps_or_repeats": cyc_bad,
        "all_gaps_or_repeats": all_bad,
        "non_fd_or_no_brs": non_fd,
        "unknown_ids": {f"0x{k:03X}": v for k, v in sorted(unknown.items())},
        "per_id": {
            f"0x{fid:03X} {spec[fid]['name']}": st for fid, st in sorted(per_id.items())
        },
        "problems": problems,
    }
    result["ok"] = bool(stopped and cyc_bad == 0 and not unknown and cyclic_frames > 0)
    with open(a.out, "w") as f:
        json.dump(result, f, indent=1)
    if not stopped:
        print(f"alive_check: no stop frame 0x{a.stop_id:03X} within {a.max_seconds}s", file=sys.stderr)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
