#!/usr/bin/env python3
"""Open-loop differential test of the C firmware against the Rust firmware.

Both binaries are started on their own pseudo-terminal, exactly as the rig's `pty` link does
(`PROGRAM --port PATH`, wait for the stderr line with "listening"). Both get the *same* octets:
Hello, an optional Configure, Start, then a synthetic stream of SensorFrames (a wobbling,
pushed robot with gyro bias, sensor noise and encoder counters starting near the i32 wrap), one
at a time in lockstep. The replies are compared field by field. In closed loop (a rig run) the
two trajectories drift apart as soon as one encoder count flips differently; open loop, every
difference is the C firmware's fixed-point arithmetic alone.

    python3 tools/diff_vs_rust.py [--c BIN] [--rust BIN] [--rust-arg ARG ...] [--samples N]
                                  [--bound] [--emit-header FILE]

--bound exits 1 if a difference exceeds the bounds below (used by `make test` when the Rust
binary is built). --emit-header writes the stream and the Rust replies as a C header for the
C unit tests (test/ref_rust.h), so they can check the controller without any Rust binary.
--rust-arg passes an argument on to the Rust firmware (repeatable): with
`--rust-arg=--params --rust-arg=FILE` it is designed for FILE, to compare with a C build against
a header of `wiprig design --params FILE --emit c-header` (tools/check_other_params.sh).
"""
import argparse
import math
import os
import pty
import random
import select
import struct
import subprocess
import sys
import termios
import time
import tty

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))

# --- protocol (SPEC.md sections 2-4, 8), written from the spec -------------------------------


def crc16(data):
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(raw):
    out = bytearray()
    block = bytearray()
    for b in raw:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(b)
    out.append(len(block) + 1)
    out += block
    return bytes(out) + b"\x00"


def cobs_decode(enc):
    out = bytearray()
    i = 0
    while i < len(enc):
        c = enc[i]
        if c == 0 or i + c > len(enc):
            return None
        out += enc[i + 1:i + c]
        i += c
        if i < len(enc):
            out.append(0)
    return bytes(out)


def frame(msg_type, seq, payload):
    raw = bytes([1, msg_type]) + struct.pack("<I", seq & 0xFFFFFFFF) + payload
    return cobs_encode(raw + struct.pack("<H", crc16(raw)))


def parse(raw):
    if raw is None or len(raw) < 8:
        return None
    body, crc = raw[:-2], struct.unpack("<H", raw[-2:])[0]
    if crc16(body) != crc:
        return None
    return body[1], struct.unpack("<I", body[2:6])[0], body[6:]


HELLO, CONFIGURE, COMMAND, SENSOR = 0x01, 0x02, 0x03, 0x04
HELLO_ACK, CONFIGURE_ACK, CONFIGURE_REFUSED, ACTUATOR = 0x81, 0x82, 0x83, 0x84


class Dut:
    def __init__(self, program, name, args=()):
        self.name = name
        master, slave = pty.openpty()
        tty.setraw(master)
        self.master = master
        path = os.ttyname(slave)
        self.proc = subprocess.Popen([program, "--port", path, *args], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        line = self.proc.stderr.readline().decode(errors="replace")
        os.close(slave)
        if "listening" not in line:
            raise SystemExit(f"{name}: did not start: {line!r}")
        self.buf = bytearray()

    def send(self, data):
        os.write(self.master, data)

    def recv(self, timeout=2.0):
        end = time.time() + timeout
        while True:
            while b"\x00" in self.buf:
                i = self.buf.index(0)
                chunk, self.buf = bytes(self.buf[:i]), self.buf[i + 1:]
                if chunk:
                    f = parse(cobs_decode(chunk))
                    if f is not None:
                        return f
            left = end - time.time()
            if left <= 0:
                return None
            r, _, _ = select.select([self.master], [], [], left)
            if r:
                try:
                    self.buf += os.read(self.master, 4096)
                except OSError:
                    return None

    def expect(self, want_type, seq, timeout=2.0):
        while True:
            f = self.recv(timeout)
            if f is None:
                raise SystemExit(f"{self.name}: no reply of type {want_type:#x} to seq {seq}")
            if f[0] == want_type and f[1] == seq:
                return f
            if f[0] in (CONFIGURE_REFUSED,) and f[1] == seq:
                raise SystemExit(f"{self.name}: Configure refused {f[2].hex()}")

    def close(self):
        os.close(self.master)
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return self.proc.returncode


# --- the synthetic sensor stream -------------------------------------------------------------

CPR = 4096 * 14          # counts per wheel revolution relative to the body
GYRO_NRAD = 133231       # 7505.75 LSB per rad/s
ACCEL_NM = 10000000      # 100 LSB per m/s^2
RATE = 1000


def clamp16(v):
    return max(-32768, min(32767, int(round(v))))


def stream(n, seed=7):
    """(encoder_left, encoder_right, gyro, accel_x, accel_z) per sample."""
    rnd = random.Random(seed)
    g, r = 9.81, 0.15
    off_l, off_r = 2**31 - 3000, -(2**31) + 1000  # cross the i32 wrap early
    out = []
    phi_prev_dot = 0.0
    for k in range(n):
        t = k / RATE
        push = 0.0 if t < 0.8 else (math.sin(math.pi * (t - 0.8) / 1.0) if t < 1.8 else 0.0)
        theta = 0.02 * math.sin(2 * math.pi * 0.7 * t) + 0.25 * push
        theta_dot = 0.02 * 2 * math.pi * 0.7 * math.cos(2 * math.pi * 0.7 * t) + \
            (0.25 * math.pi * math.cos(math.pi * (t - 0.8)) if 0.8 <= t < 1.8 else 0.0)
        phi = -3.0 * (1 - math.cos(min(t, 2.5) * math.pi / 2.5)) + 0.3 * math.sin(3.0 * t)
        phi_dot = -3.0 * math.pi / 2.5 * math.sin(min(t, 2.5) * math.pi / 2.5) * (t < 2.5) + \
            0.9 * math.cos(3.0 * t)
        phi_ddot = (phi_dot - phi_prev_dot) * RATE if k else 0.0
        phi_prev_dot = phi_dot
        rel = (phi - theta) * CPR / (2 * math.pi)
        el = ((int(math.floor(rel)) + off_l + 2**31) % 2**32) - 2**31
        er = ((int(math.floor(rel + rnd.choice((0, 0, 1)))) + off_r + 2**31) % 2**32) - 2**31
        gyro = clamp16((theta_dot + 0.004 + rnd.gauss(0, 0.003)) * 1e9 / GYRO_NRAD)
        ax = -g * math.sin(theta) + r * phi_ddot * math.cos(theta) + rnd.gauss(0, 0.05)
        az = g * math.cos(theta) + r * phi_ddot * math.sin(theta) + rnd.gauss(0, 0.05)
        out.append((el, er, gyro, clamp16(ax * 1e9 / ACCEL_NM), clamp16(az * 1e9 / ACCEL_NM)))
    return out


# --- running both ---------------------------------------------------------------------------

def run(program, name, samples, configure, args=()):
    d = Dut(program, name, args)
    seq = 0
    d.send(b"\x00" + frame(HELLO, seq, struct.pack("<BBIIII", 1, 0, RATE, CPR, GYRO_NRAD,
                                                         ACCEL_NM)))
    ack = d.expect(HELLO_ACK, seq)
    fw = ack[2][2:18].rstrip(b"\x00").decode(errors="replace")
    seq += 1
    if configure is not None:
        d.send(frame(CONFIGURE, seq, configure))
        d.expect(CONFIGURE_ACK, seq)
        seq += 1
    d.send(frame(COMMAND, seq, struct.pack("<BBH", 1, 0, 60000)))
    seq += 1
    replies = []
    for k, (el, er, gy, ax, az) in enumerate(samples):
        d.send(frame(SENSOR, seq, struct.pack("<iihhhI", el, er, gy, ax, az, k * 1000)))
        f = d.expect(ACTUATOR, seq)
        replies.append(struct.unpack("<hhiiiH", f[2]))
        seq += 1
    d.send(frame(COMMAND, seq, struct.pack("<BBH", 2, 0, 0)))
    rc = d.close()
    return fw, replies, rc


FIELDS = ["motor_mv", "motor_right_mv", "fd_hat_mn", "theta_hat_urad", "phi_ref_urad", "status"]
# Bounds on |C - Rust| (open loop): a few LSB of each telemetry unit beyond the quantization
# figures measured (see the make test output and docs).
# "status" counts differing samples (+1000 per sample differing in a bit other than
# HFMC_ACTIVE / SATURATED, which may flip on a threshold).
BOUNDS = {"motor_mv": 3, "fd_hat_mn": 5, "theta_hat_urad": 4, "phi_ref_urad": 50, "status": 5}


def configure_payload(hfmc, observer, h, lower, upper, pole):
    return struct.pack("<HBBiIIi", 0x1F, hfmc, observer, h, lower, upper, pole)


CASES = [
    ("defaults", None),
    ("min-norm p=50 H=-0.6 dz 2-12 N", configure_payload(1, 1, -600000, 2000, 12000, -50000)),
    ("wheel-row p=5 H=-0.05 hard threshold 8 N", configure_payload(1, 2, -50000, 8000, 8000, -5000)),
]


def compare(c_rep, r_rep):
    worst = {}
    for i, name in enumerate(FIELDS):
        if name == "motor_right_mv":
            continue
        if name == "status":
            # A flag may flip where |F_hat| sits on a dead-zone threshold or u on V_max:
            # count the samples whose status differs, and any difference in other bits.
            diff = [j for j, (a, b) in enumerate(zip(c_rep, r_rep)) if a[i] != b[i]]
            other = [j for j in diff if (c_rep[j][i] ^ r_rep[j][i]) & ~(0x0008 | 0x0002)]
            k = (other or diff or [0])[0]
            worst["status"] = (len(other) * 1000 + len(diff), k, c_rep[k][i], r_rep[k][i])
            continue
        diffs = [abs(a[i] - b[i]) for a, b in zip(c_rep, r_rep)]
        k = max(range(len(diffs)), key=lambda j: diffs[j])
        worst[name] = (diffs[k], k, c_rep[k][i], r_rep[k][i])
    return worst


def emit_header(path, samples, cases):
    with open(path, "w") as f:
        f.write("/* Generated by tools/diff_vs_rust.py --emit-header: a synthetic sensor stream and\n"
                " * the Rust firmware's ActuatorFrame replies to it (open loop), per Configure case.\n"
                " * Do not edit; regenerate with the Rust firmware built. */\n")
        f.write("#ifndef REF_RUST_H\n#define REF_RUST_H\n\n")
        f.write(f"#define REF_N {len(samples)}\n#define REF_CASES {len(cases)}\n"
                f"#define REF_STRIDE {STRIDE} /* replies kept for every REF_STRIDE-th sample */\n")
        f.write(f"#define REF_CPR {CPR}uL\n#define REF_GYRO_NRAD {GYRO_NRAD}uL\n"
                f"#define REF_ACCEL_NM {ACCEL_NM}uL\n#define REF_RATE {RATE}uL\n\n")
        f.write("/* encoder_left, encoder_right, gyro, accel_x, accel_z */\n")
        f.write("static const int32_t ref_sensors[REF_N][5] = {\n")
        for s in samples:
            f.write("    {%dL, %dL, %d, %d, %d},\n" % (s[0] if s[0] != -2**31 else -2**31 + 1, s[1], s[2], s[3], s[4]))
        f.write("};\n\n/* Configure per case: mask, hfmc, observer, h, lower, upper, pole (mask 0 = none) */\n")
        f.write("static const int32_t ref_configure[REF_CASES][7] = {\n")
        for _, cfg in cases:
            if cfg is None:
                f.write("    {0, 0, 0, 0, 0, 0, 0},\n")
            else:
                f.write("    {%d, %d, %d, %dL, %dL, %dL, %dL},\n" % struct.unpack("<HBBiIIi", cfg))
        f.write("};\n\n/* Rust replies: motor_left_mv, fd_hat_mn, theta_hat_urad, phi_ref_urad, status */\n")
        f.write("static const int32_t ref_replies[REF_CASES][REF_N / REF_STRIDE][5] = {\n")
        for _, _, reps in cases_replies:
            f.write("  {\n")
            for r in reps[::STRIDE]:
                f.write("    {%d, %dL, %dL, %dL, %d},\n" % (r[0], r[2], r[3], r[4], r[5]))
            f.write("  },\n")
        f.write("};\n\n#endif\n")


cases_replies = []
STRIDE = 10


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--c", default=os.path.join(HERE, "..", "build", "wiprig-fw-c"))
    built = [os.path.join(ROOT, "target", p, "wiprig-firmware") for p in ("release", "debug")]
    ap.add_argument("--rust", default=os.environ.get(
        "WIPRIG_FIRMWARE_RS", next((b for b in built if os.access(b, os.X_OK)), built[0])))
    ap.add_argument("--rust-arg", action="append", default=[])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--bound", action="store_true")
    ap.add_argument("--emit-header")
    a = ap.parse_args()
    if not os.access(a.rust, os.X_OK):
        print(f"== Rust differential test skipped: no Rust firmware at {a.rust} "
              "(cargo build --release --bin wiprig-firmware)")
        return 0
    samples = stream(a.samples)
    ok = True
    for label, cfg in CASES:
        fw_r, rep_r, _ = run(a.rust, "rust", samples, cfg, a.rust_arg)
        cases_replies.append((label, cfg, rep_r))
        if a.emit_header:
            continue
        fw_c, rep_c, rc = run(a.c, "c", samples, cfg)
        worst = compare(rep_c, rep_r)
        print(f"== open loop, {len(samples)} samples, case '{label}': {fw_c} vs {fw_r} "
              f"(C exit {rc})")
        for name, (d, k, cv, rv) in worst.items():
            bad = a.bound and d > BOUNDS[name]
            ok = ok and not bad
            what = "samples differing" if name == "status" else "max |C - Rust|"
            print(f"   {what:17s} {name:15s} = {d:6d}  (sample {k}: C {cv}, Rust {rv})"
                  f"{'  > bound ' + str(BOUNDS[name]) if bad else ''}")
    if a.emit_header:
        emit_header(a.emit_header, samples, CASES)
        print(f"wrote {a.emit_header}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
