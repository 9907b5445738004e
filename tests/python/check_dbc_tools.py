#!/usr/bin/env python3
"""What third-party tools read from protocol.dbc: loaded by cantools and by canmatrix, both must
see a CAN FD bus with its nominal and data bit rates, CAN FD messages with bit-rate switch, a
comment on every message and signal, and the invalid marker of every signed physical signal as
the value description SNA (so a tool shows "SNA", not a plausible number).

usage: check_dbc_tools.py PROTOCOL.dbc NOMINAL_BPS DATA_BPS
Exits 1 on any finding, printing each.
"""
import sys

import canmatrix.formats
import cantools


def sna_raw(bits: int) -> int:
    return -(1 << (bits - 1))


def check_cantools(path, nominal, data, errors):
    db = cantools.database.load_file(path)
    attrs = db.dbc.attributes
    if attrs.get("BusType") is None or attrs["BusType"].value != "CAN FD":
        errors.append("cantools: BusType is not 'CAN FD'")
    if not db.buses or db.buses[0].baudrate != nominal:
        errors.append(f"cantools: bus baudrate {db.buses[0].baudrate if db.buses else None} != {nominal}")
    if attrs.get("BaudrateCANFD") is None or int(attrs["BaudrateCANFD"].value) != data:
        errors.append(f"cantools: BaudrateCANFD != {data}")
    n_sna = 0
    for msg in db.messages:
        if not msg.is_fd:
            errors.append(f"cantools: {msg.name} is not CAN FD")
        if msg.dbc.attributes["CANFD_BRS"].value != 1:
            errors.append(f"cantools: {msg.name} has no bit-rate switch")
        if not msg.comment:
            errors.append(f"cantools: {msg.name} has no comment")
        for sig in msg.signals:
            where = f"cantools: {msg.name}.{sig.name}"
            if not sig.comment:
                errors.append(f"{where} has no comment")
            physical = sig.is_signed and sig.scale != 1
            choices = sig.choices or {}
            if physical:
                raw = sna_raw(sig.length)
                if str(choices.get(raw)) != "SNA":
                    errors.append(f"{where}: raw {raw} is {choices.get(raw)!r}, not SNA")
                n_sna += 1
        # A frame with every signed physical signal at its marker decodes to SNA, not a number.
        values = {}
        for sig in msg.signals:
            if sig.is_signed and sig.scale != 1:
                values[sig.name] = sna_raw(sig.length)
            elif sig.choices:
                values[sig.name] = min(sig.choices)
            else:
                values[sig.name] = 0
        payload = msg.encode(values, scaling=False, strict=False)
        decoded = msg.decode(payload, decode_choices=True, scaling=True)
        for sig in msg.signals:
            if sig.is_signed and sig.scale != 1 and str(decoded[sig.name]) != "SNA":
                errors.append(f"cantools: {msg.name}.{sig.name} decodes the marker as {decoded[sig.name]!r}")
    return len(db.messages), n_sna


def check_canmatrix(path, nominal, data, errors):
    dbs = canmatrix.formats.loadp(path)
    db = next(iter(dbs.values()))
    if db.attributes.get("BusType") != "CAN FD":
        errors.append(f"canmatrix: BusType {db.attributes.get('BusType')!r}")
    for key, want in (("Baudrate", nominal), ("BaudrateCANFD", data)):
        if int(db.attributes.get(key, -1)) != want:
            errors.append(f"canmatrix: {key} {db.attributes.get(key)!r} != {want}")
    for frame in db.frames:
        if not frame.is_fd:
            errors.append(f"canmatrix: {frame.name} is not CAN FD")
        if frame.attribute("VFrameFormat", db) != "StandardCAN_FD":
            errors.append(f"canmatrix: {frame.name} VFrameFormat {frame.attribute('VFrameFormat', db)!r}")
        if not frame.comment:
            errors.append(f"canmatrix: {frame.name} has no comment")
        for sig in frame.signals:
            where = f"canmatrix: {frame.name}.{sig.name}"
            if not sig.comment:
                errors.append(f"{where} has no comment")
            if sig.is_signed and float(sig.factor) != 1:
                raw = sna_raw(sig.size)
                if sig.values.get(raw) != "SNA":
                    errors.append(f"{where}: raw {raw} is {sig.values.get(raw)!r}, not SNA")
    return len(db.frames)


def main() -> int:
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    path, nominal, data = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    errors = []
    n_msgs, n_sna = check_cantools(path, nominal, data, errors)
    n_frames = check_canmatrix(path, nominal, data, errors)
    if n_frames != n_msgs:
        errors.append(f"canmatrix sees {n_frames} frames, cantools {n_msgs}")
    for e in errors:
        print("DBC", e)
    if errors:
        print(f"{len(errors)} findings")
        return 1
    print(
        f"cantools {cantools.__version__} and canmatrix {canmatrix.__version__}: CAN FD "
        f"{nominal} / {data} bit/s, {n_msgs} messages with comments, {n_sna} signals with SNA"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
