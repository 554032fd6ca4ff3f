#!/usr/bin/env python3
"""Checks a design header's observer bases, r and d against an independent derivation.

    python3 tools/check_design_header.py [HEADER ...]   (default generated/wiprig_gains.h)

The header (`wiprig design --emit c-header`) prints the parameter set it was designed for on its
"Params:" line. From those parameters alone, without any Rust code, this script derives

- the linearization at the upright equilibrium (docs/model.md, "Nonlinear plant"):
      E0 = [[E11, E12], [E12, E22]],  E0 [phi'', theta'']' = rhs,
      A rows 2/4 = E0^-1 [[0, -beta, 0, beta], [0, beta, M g l, -beta]],
      B = E0^-1 [alpha, -alpha],  W = E0^-1 [-r, -d],
- the unit-pole observer bases L1 (L1 W = 1) of the three gain choices
  (firmware/src/design/observer.rs module docs; docs/model.md table), and
  L1A = L1 A, L1B = L1 B (ObserverBasis; on the DSP L = p L1 for any pole p),

and checks that the header's WIPRIG_OBS_<CHOICE>_L1 / _L1A / _L1B, WIPRIG_WHEEL_RADIUS,
WIPRIG_PUSH_HEIGHT and WIPRIG_V_MAX decode to them within their Q resolution (one LSB), and that
WIPRIG_OBS_L is p L1 of the header's observer choice. Exit 1 on a mismatch.
"""
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
CHOICES = ["moment", "min-norm", "wheel-row"]  # ObserverChoice::index order


def linearize(p):
    n2jm = 2.0 * p["n"] ** 2 * p["J_m"]
    e11 = 2.0 * p["J"] + (p["M"] + 2.0 * p["m"]) * p["r"] ** 2 + n2jm
    e22 = p["I_cg"] + p["M"] * p["l_cg"] ** 2 + n2jm
    e12 = p["M"] * p["r"] * p["l_cg"] - n2jm
    alpha = 2.0 * p["n"] * p["K_t"] / p["R_m"]
    beta = 2.0 * p["n"] ** 2 * (p["b_m"] + p["K_t"] * p["K_e"] / p["R_m"])
    mgl = p["M"] * p["g"] * p["l_cg"]
    det = e11 * e22 - e12 * e12
    inv = [[e22 / det, -e12 / det], [-e12 / det, e11 / det]]

    def solve(v):
        return [inv[0][0] * v[0] + inv[0][1] * v[1], inv[1][0] * v[0] + inv[1][1] * v[1]]

    rhs = [[0.0, 0.0], [-beta, beta], [0.0, mgl], [beta, -beta]]
    cols = [solve(rhs[j]) for j in range(4)]
    a = [[0.0, 1.0, 0.0, 0.0], [cols[j][0] for j in range(4)],
         [0.0, 0.0, 0.0, 1.0], [cols[j][1] for j in range(4)]]
    bb = solve([alpha, -alpha])
    ww = solve([-p["r"], -p["d"]])
    return dict(e11=e11, e22=e22, e12=e12, A=a, B=[0.0, bb[0], 0.0, bb[1]],
                W=[0.0, ww[0], 0.0, ww[1]])


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def unit_basis(p, lin, choice):
    w = lin["W"]
    if choice == "moment":
        s = -1.0 / (p["r"] + p["d"])
        raw = [0.0, s * (lin["e11"] + lin["e12"]), 0.0, s * (lin["e12"] + lin["e22"])]
    elif choice == "wheel-row":
        s = -1.0 / p["r"]
        raw = [0.0, s * lin["e11"], 0.0, s * lin["e12"]]
    else:
        ww = dot(w, w)
        raw = [x / ww for x in w]
    lw = dot(raw, w)
    l1 = [x / lw for x in raw]
    l1a = [sum(l1[i] * lin["A"][i][j] for i in range(4)) for j in range(4)]
    return l1, l1a, dot(l1, lin["B"])


def read_header(path):
    text = open(path).read()
    m = re.search(r"^ \* Params: (.*)$", text, re.M)
    if not m:
        raise SystemExit(f"{path}: no 'Params:' line")
    params = {k: float(v) for k, v in (kv.split("=") for kv in m.group(1).split(", "))}
    macros = {}
    for name, body in re.findall(r"^#define (WIPRIG_\w+) (.*)$", text, re.M):
        macros[name] = body.split("/*")[0].strip()
    return params, macros


def ints(body):
    return [int(v) for v in re.findall(r"\(\(int32_t\)(-?\d+)L\)", body)]


def decode(macros, name):
    bits = int(macros[name + "_QBITS"])
    vals = ints(macros[name + "_Q"])
    return [v / 2.0 ** bits for v in vals], 1.0 / 2.0 ** bits


def check(path):
    p, mac = read_header(path)
    lin = linearize(p)
    bad = []
    worst = 0.0

    def near(what, got, want, lsb):
        nonlocal worst
        # Half an LSB of rounding plus the float differences of two derivations.
        tol = lsb + 1e-9 * max(1.0, abs(want))
        worst = max(worst, abs(got - want) / lsb)
        if abs(got - want) > tol:
            bad.append(f"{what}: header {got!r}, derived {want!r} (tolerance {tol:.3g})")

    for ci, c in enumerate(CHOICES):
        tag = c.replace("-", "_").upper()
        l1, l1a, l1b = unit_basis(p, lin, c)
        for key, want in (("L1", l1), ("L1A", l1a)):
            got, lsb = decode(mac, f"WIPRIG_OBS_{tag}_{key}")
            for i in range(4):
                near(f"WIPRIG_OBS_{tag}_{key}[{i}]", got[i], want[i], lsb)
        got, lsb = decode(mac, f"WIPRIG_OBS_{tag}_L1B")
        # The moment choice's L1 B is zero by construction (the header prints an exact 0).
        near(f"WIPRIG_OBS_{tag}_L1B", got[0], l1b, lsb + 1e-12 * sum(abs(x) for x in l1))
        if int(mac["WIPRIG_DESIGN_OBSERVER_CHOICE"].split()[0]) == ci:
            pole, _ = decode(mac, "WIPRIG_OBS_POLE")
            got, lsb = decode(mac, "WIPRIG_OBS_L")
            for i in range(4):
                near(f"WIPRIG_OBS_L[{i}] = p L1", got[i], pole[0] * l1[i], lsb)
    for name, key in (("WIPRIG_WHEEL_RADIUS", "r"), ("WIPRIG_PUSH_HEIGHT", "d"),
                      ("WIPRIG_V_MAX", "V_max")):
        got, lsb = decode(mac, name)
        near(name, got[0], p[key], lsb)
    if bad:
        print(f"error: {path} disagrees with the derivation from its own Params line:")
        for b in bad:
            print("   " + b)
        return False
    print(f"== {os.path.relpath(path)}: observer bases (3 choices), r, d, V_max match an "
          f"independent linearization of its Params (worst {worst:.2f} LSB)")
    return True


def main():
    paths = sys.argv[1:] or [os.path.join(HERE, "..", "generated", "wiprig_gains.h")]
    ok = all([check(p) for p in paths])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
