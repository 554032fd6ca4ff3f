#!/usr/bin/env python3
"""Independent check of the golden vectors against SPEC.md.

Shares no code with the Rust crate: COBS and CRC-16/IBM-3740 are written out
here (the CRC as a bitwise loop), and the layouts are SPEC.md's tables typed in
again as struct formats. Run it after regenerating the vector files:

    python3 protocol/vectors/verify_vectors.py

It exits non-zero on the first mismatch. Not run in CI (CI has no Python
requirement); the Rust test tests/golden.rs guards the files there.
"""

import os
import struct
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

# SPEC.md tables: type name -> (code, [(field, struct format)]), wire order.
# "x" marks a reserved octet; "16s" the firmware name.
LAYOUTS = {
    "Hello": (0x01, [("protocol_version", "B"), (None, "x"), ("sample_rate_hz", "I"),
                     ("encoder_counts_per_rev", "I"), ("gyro_nrad_s_per_lsb", "I"),
                     ("accel_nm_s2_per_lsb", "I")]),
    "Configure": (0x02, [("field_mask", "H"), ("hfmc_enabled", "B"), ("observer", "B"),
                         ("h_gain_urad_per_ns", "i"), ("dead_zone_lower_mn", "I"),
                         ("dead_zone_upper_mn", "I"), ("observer_pole_mrad_s", "i")]),
    "Command": (0x03, [("kind", "B"), (None, "x"), ("watchdog_ms", "H")]),
    "SensorFrame": (0x04, [("encoder_left", "i"), ("encoder_right", "i"), ("gyro", "h"),
                           ("accel_x", "h"), ("accel_z", "h"), ("rig_tick_us", "I")]),
    "RigHeartbeat": (0x05, [("uptime_ms", "I")]),
    "HelloAck": (0x81, [("protocol_version", "B"), ("status", "B"), ("firmware_name", "16s"),
                        ("firmware_major", "B"), ("firmware_minor", "B"),
                        ("firmware_patch", "H"), ("capabilities", "I")]),
    "ConfigureAck": (0x82, [("applied_mask", "H")]),
    "ConfigureRefused": (0x83, [("reason", "B"), ("field", "B")]),
    "ActuatorFrame": (0x84, [("motor_left_mv", "h"), ("motor_right_mv", "h"),
                             ("fd_hat_mn", "i"), ("theta_hat_urad", "i"),
                             ("phi_ref_urad", "i"), ("status", "H")]),
    "Fault": (0x85, [("code", "B"), (None, "x"), ("detail", "I")]),
    "DutHeartbeat": (0x86, [("uptime_ms", "I"), ("status", "H")]),
}
PROTOCOL_VERSION = 1
FROZEN = {0x01, 0x81}
BY_CODE = {code: (name, fields) for name, (code, fields) in LAYOUTS.items()}


def crc16_ibm_3740(data):
    """Bitwise CRC-16/IBM-3740: poly 0x1021, init 0xFFFF, no reflection, xorout 0."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_decode(body):
    """Decodes one COBS frame without its delimiter; raises ValueError if invalid."""
    out = bytearray()
    i = 0
    while i < len(body):
        code = body[i]
        if code == 0 or i + code > len(body):
            raise ValueError("cobs")
        out += body[i + 1:i + code]
        i += code
        if i < len(body) and code != 0xFF:
            out.append(0)
    return bytes(out)


def cobs_encode(raw):
    out = bytearray()
    for block in raw.split(b"\x00"):
        assert len(block) < 254
        out.append(len(block) + 1)
        out += block
    return bytes(out) + b"\x00"


def fmt(fields):
    return "<" + "".join(f for _, f in fields)


def classify(wire, max_body=35):
    """Returns (name, version, seq, {field: value}) or raises ValueError(kind)."""
    assert wire and wire[-1] == 0
    body = wire[:-1]
    if len(body) > max_body:
        raise ValueError("oversize")
    if 0 in body:
        raise ValueError("cobs")
    raw = cobs_decode(body)
    if len(raw) < 8:
        raise ValueError("runt")
    if crc16_ibm_3740(raw[:-2]) != struct.unpack("<H", raw[-2:])[0]:
        raise ValueError("crc")
    version, code, seq = struct.unpack("<BBI", raw[:6])
    if version != PROTOCOL_VERSION and code not in FROZEN:
        raise ValueError("version_mismatch")
    if code not in BY_CODE:
        raise ValueError("unknown_type")
    name, fields = BY_CODE[code]
    payload = raw[6:-2]
    if len(payload) != struct.calcsize(fmt(fields)):
        raise ValueError("bad_length")
    values = iter(struct.unpack(fmt(fields), payload))
    out = {"version": version, "seq": seq}
    for field, f in fields:
        if field is None:
            continue
        v = next(values)
        out[field] = v.rstrip(b"\x00").decode("ascii") if f == "16s" else v
    return name, out


def lines(path):
    with open(os.path.join(HERE, path)) as fh:
        for line in fh:
            line = line.strip()
            if line and not line.startswith("#"):
                yield [c.strip() for c in line.split("|")]


def parse_fields(text):
    out = {}
    for kv in text.split():
        k, v = kv.split("=", 1)
        out[k] = v if k == "firmware_name" else int(v)
    return out


def main():
    n = 0
    for name, ty, fields_text, hexs in lines("vectors.txt"):
        wire = bytes.fromhex(hexs)
        want = parse_fields(fields_text)
        got_ty, got = classify(wire)
        assert got_ty == ty, (name, got_ty, ty)
        assert got == want, (name, got, want)
        # Re-encode from the fields: reserved octets zero, name zero-padded.
        code, layout = LAYOUTS[ty]
        vals = []
        for field, f in layout:
            if field is None:
                continue
            v = want[field]
            vals.append(v.encode("ascii").ljust(16, b"\x00") if f == "16s" else v)
        raw = struct.pack("<BBI", want["version"], code, want["seq"])
        raw += struct.pack(fmt(layout), *vals)
        raw += struct.pack("<H", crc16_ibm_3740(raw))
        assert cobs_encode(raw) == wire, (name, cobs_encode(raw).hex(" "), hexs)
        n += 1
    for name, ty, fields_text, hexs in lines("lenient.txt"):
        got_ty, got = classify(bytes.fromhex(hexs))
        assert got_ty == ty, name
        for k, v in parse_fields(fields_text).items():
            assert got[k] == v, (name, k, got[k], v)
        n += 1
    for name, error, hexs in lines("invalid.txt"):
        try:
            classify(bytes.fromhex(hexs))
        except ValueError as e:
            assert str(e) == error, (name, str(e), error)
        else:
            raise AssertionError(f"{name}: decoded but should be {error}")
        n += 1
    assert crc16_ibm_3740(b"123456789") == 0x29B1
    print(f"{n} vectors OK (independent COBS, bitwise CRC-16/IBM-3740, SPEC layouts)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
