#!/usr/bin/env python3
"""Independent check of the Rust encoder: decode every Rust-encoded frame with cantools and the
DBC, and compare every signal with the value the Rust side meant to send.

usage: check_cantools.py PROTOCOL.dbc FRAMES.jsonl

Per frame:
  * the CRC byte is recomputed here (CRC-8/SAE-J1850, poly 0x1D, init 0xFF, xorout 0xFF, over
    the message's E2E_DataID attribute, low byte first, then, for a message with
    E2E_CycleBound = 1, bits 8..31 of the record's cycle as three bytes, low first, then bytes
    1..) and must match;
  * the message must be CAN FD with the right length;
  * every signal decoded by cantools must equal the intended input clamped to the DBC range
    [min, max], within half a resolution step (integers: exactly).
Exits 1 on any mismatch, printing each.
"""
import json
import sys

import cantools


def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    assert crc8_j1850(b"123456789") == 0x4B, "CRC self-check"
    db = cantools.database.load_file(sys.argv[1])
    errors = []
    frames = 0
    checked = 0
    seen = set()
    with open(sys.argv[2]) as f:
        for lineno, line in enumerate(f, 1):
            rec = json.loads(line)
            data = bytes.fromhex(rec["data"])
            msg = db.get_message_by_frame_id(rec["id"])
            seen.add(msg.name)
            where = f"line {lineno} {msg.name} {rec['data']}"
            frames += 1
            if not msg.is_fd:
                errors.append(f"{where}: message is not CAN FD in the DBC")
            if len(data) != msg.length:
                errors.append(f"{where}: length {len(data)} != DBC {msg.length}")
                continue
            data_id = msg.dbc.attributes["E2E_DataID"].value
            implicit = bytes([data_id & 0xFF, data_id >> 8])
            bound = msg.dbc.attributes.get("E2E_CycleBound")
            if bound is not None and bound.value == 1:
                implicit += (rec["cycle"] >> 8).to_bytes(3, "little")
            want_crc = crc8_j1850(implicit + data[1:])
            if data[0] != want_crc:
                errors.append(f"{where}: CRC {data[0]:#04x}, independent CRC {want_crc:#04x}")
            decoded = msg.decode(data, decode_choices=False, scaling=True)
            expect = rec["expect"]
            for sig in msg.signals:
                if sig.name == "crc":
                    continue
                if sig.name not in expect:
                    errors.append(f"{where}: no expected value for {sig.name}")
                    continue
                want = float(expect[sig.name])
                lo, hi = sig.minimum, sig.maximum
                want = min(max(want, lo), hi)
                got = float(decoded[sig.name])
                integer = sig.scale == 1 and sig.offset == 0
                tol = 0.0 if integer else sig.scale / 2 * (1 + 1e-9) + 1e-12
                checked += 1
                if abs(got - want) > tol:
                    errors.append(f"{where}: {sig.name} cantools {got!r} expected {want!r} (tol {tol:g})")
    missing = {m.name for m in db.messages} - seen
    if missing:
        errors.append(f"no frames of {sorted(missing)} in the input")
    for e in errors[:50]:
        print("MISMATCH", e)
    if errors:
        print(f"{len(errors)} mismatches in {frames} frames ({checked} signals)")
        return 1
    print(f"cantools {cantools.__version__}: {frames} frames, {checked} signals of {len(db.messages)} messages match")
    return 0


if __name__ == "__main__":
    sys.exit(main())
