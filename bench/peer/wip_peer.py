#!/usr/bin/env python3
"""Peer implementation of wiprig's `paper-b` HFMC-on run, written the way a control engineer
would write it: numpy/scipy, one plain loop over the 1 ms samples.

Same plant (docs/model.md, "Nonlinear plant"; reference parameters), same RK4 at the
same step (1 substep per 1 ms sample, voltage and push held over it), same sensors as the
firmware sees them (encoder counts on the motor shaft measuring n (phi - theta), 16-bit gyro
word, 12-bit accelerometer words at 0.25 m above the axle, noise and bias off), same firmware
(complementary filter with the axle-acceleration compensation, encoder rate filter, gyro-bias
calibration, reduced-order disturbance observer with the `moment` gain, HFMC with the soft dead
zone, discrete LQR designed on the ZOH model), and the same lockstep order of operations as
`rig/src/lockstep.rs`:

    for k in 0 .. N-1:       t = k T
        raw   = sensors(kinematics at t)          (accelerations from the previous step's input)
        V, F^ = controller(raw)                    (V sent as integer mV, F^ as integer mN)
        F     = push(t)                            (held over the step, like V)
        record t, phi(t), theta(t), F, F^
        x     = RK4(x, T, V, F)

Prints the figures as JSON. `--self-test` checks the linearization and the gains against the
figures in docs/model.md and README.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import scipy.linalg
import scipy.signal

TAU = 2.0 * math.pi

# --- reference parameter set (plant-emulator/src/params.rs, docs/model.md) ----------
P = dict(M=25.0, l_cg=0.32, d=0.70, I_cg=2.0, m=2.0, r=0.15, J=0.025, J_m=5e-4, b_m=7e-4,
         K_t=0.07, K_e=0.07, R_m=0.10, n=14.0, V_max=24.0, g=9.81)

# --- design defaults (firmware/src/design/mod.rs, firmware/src/controller/*) -----------------
Q_DIAG = [100.0, 7.3, 1.0, 1.0]
R_WEIGHT = 1.0
RATE_HZ = 1000
OBSERVER_POLE = 20.0          # rad/s, `moment` gain
H_GAIN = -0.4                 # rad per N s (negative: F_d points toward -x)
DEAD_ZONE = (5.0, 15.0)       # N
COMPLEMENTARY_TAU = 2.0       # s
RATE_FILTER_TAU = 0.004       # s
AXLE_ACCEL_TAU = 0.05         # s
BIAS_SAMPLES = 200

# --- sensors (plant-emulator/src/sensors.rs defaults) -----------------------------------------
ENC_COUNTS_PER_REV = 4096     # on the motor shaft
GYRO_LSB_PER_RAD_S = 7505.75
GYRO_BITS = 16
ACC_LSB_PER_M_S2 = 100.0
ACC_BITS = 12
ACC_HEIGHT = 0.25             # m above the axle

# --- scenario (rig/src/presets.rs, paper-b hfmc-on) ------------------------------------
PUSH_PEAK = 50.0              # N, at d, positive toward -x
PUSH_START = 1.0              # s
PUSH_DURATION = 1.0           # s
SUBSTEPS = 1                  # RK4 substeps per 1 ms sample (the rig's plant.substeps)
FALL_ANGLE = math.radians(75.0)  # the plant's floor contact; never reached in this run


def coefficients(p):
    n2jm = 2.0 * p["n"] ** 2 * p["J_m"]
    return dict(
        e11=2.0 * p["J"] + (p["M"] + 2.0 * p["m"]) * p["r"] ** 2 + n2jm,
        e22=p["I_cg"] + p["M"] * p["l_cg"] ** 2 + n2jm,
        mrl=p["M"] * p["r"] * p["l_cg"],
        n2jm=n2jm,
        alpha=2.0 * p["n"] * p["K_t"] / p["R_m"],
        beta=2.0 * p["n"] ** 2 * (p["b_m"] + p["K_t"] * p["K_e"] / p["R_m"]),
        mgl=p["M"] * p["g"] * p["l_cg"],
    )


C = coefficients(P)


def rates(x, v, force, moment):
    """dx/dt of x = [phi, phi', theta, theta'] under voltage v (both motors) and a push of
    `force` N (toward -x) with `moment` N m about the axle."""
    _, dphi, th, dth = x
    s, c = np.sin(th), np.cos(th)
    torque = C["alpha"] * v - C["beta"] * (dphi - dth)
    e12 = C["mrl"] * c - C["n2jm"]
    E = np.array([[C["e11"], e12], [e12, C["e22"]]])
    rhs = np.array([torque + C["mrl"] * s * dth * dth - force * P["r"],
                    -torque + C["mgl"] * s - moment * c])
    phi_dd, th_dd = solve_mass(E, rhs)
    return np.array([dphi, phi_dd, dth, th_dd])


def solve_cramer(E, rhs):
    """The 2x2 solve written out (Cramer's rule, one division), for `--mass-solve cramer`."""
    inv_det = 1.0 / (E[0, 0] * E[1, 1] - E[0, 1] * E[1, 0])
    return ((E[1, 1] * rhs[0] - E[0, 1] * rhs[1]) * inv_det,
            (E[0, 0] * rhs[1] - E[1, 0] * rhs[0]) * inv_det)


SOLVERS = {"cramer": solve_cramer, "linalg": np.linalg.solve}
solve_mass = solve_cramer            # set by simulate()


def rk4(x, h, v, force, moment):
    k1 = rates(x, v, force, moment)
    k2 = rates(x + 0.5 * h * k1, v, force, moment)
    k3 = rates(x + 0.5 * h * k2, v, force, moment)
    k4 = rates(x + h * k3, v, force, moment)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def push(t):
    """The half-sine push at d: (force, moment about the axle)."""
    if PUSH_START <= t < PUSH_START + PUSH_DURATION:
        f = PUSH_PEAK * np.sin(np.pi / PUSH_DURATION * (t - PUSH_START))
        return f, f * P["d"]
    return 0.0, 0.0


# --- linearization and design -----------------------------------------------------------------

def linearize():
    """A, B, W at the upright equilibrium: E0^-1 times the linearized right-hand sides."""
    e12 = C["mrl"] - C["n2jm"]
    E0 = np.array([[C["e11"], e12], [e12, C["e22"]]])
    b, a = C["beta"], C["alpha"]
    # rows: d(rhs)/d[phi, phi', theta, theta'], then d/dV, d/dF_d
    drhs = np.array([[0.0, -b, 0.0, b], [0.0, b, C["mgl"], -b]])
    acc = np.linalg.solve(E0, np.column_stack([drhs, [a, -a], [-P["r"], -P["d"]]]))
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1], A[3] = acc[0, :4], acc[1, :4]
    B = np.array([0.0, acc[0, 4], 0.0, acc[1, 4]])
    W = np.array([0.0, acc[0, 5], 0.0, acc[1, 5]])
    return A, B, W, E0


def jacobian_fd(h=1e-6):
    """Central-difference Jacobian of the nonlinear model at the origin (self-test only)."""
    x0 = np.zeros(4)
    A = np.column_stack([(rates(x0 + h * e, 0.0, 0.0, 0.0) - rates(x0 - h * e, 0.0, 0.0, 0.0))
                         / (2 * h) for e in np.eye(4)])
    B = (rates(x0, h, 0.0, 0.0) - rates(x0, -h, 0.0, 0.0)) / (2 * h)
    W = (rates(x0, 0.0, h, h * P["d"]) - rates(x0, 0.0, -h, -h * P["d"])) / (2 * h)
    return A, B, W


def lqr(A, B, Q, R):
    X = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ X)


def dlqr(Ad, Bd, Q, R):
    X = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    return np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad)


def design(rate_hz=RATE_HZ, pole=OBSERVER_POLE):
    T = 1.0 / rate_hz
    A, B, W, E0 = linearize()
    Bm = B.reshape(4, 1)
    Q, R = np.diag(Q_DIAG), np.array([[R_WEIGHT]])
    K = lqr(A, Bm, Q, R).ravel()
    # ZOH model of x' = A x + B V + W F_d, the cost as the rectangle rule of the continuous one
    Ad, BWd, *_ = scipy.signal.cont2discrete((A, np.column_stack([B, W]), np.eye(4),
                                              np.zeros((4, 2))), T, method="zoh")
    Bd = BWd[:, :1]
    Kd = dlqr(Ad, Bd, Q * T, R * T).ravel()
    # Reduced-order observer, `moment` gain: L y = angular momentum about the contact point
    L = -(pole / (P["r"] + P["d"])) * np.array([0.0, E0[0, 0] + E0[0, 1], 0.0,
                                                E0[0, 1] + E0[1, 1]])
    L *= pole / (L @ W)                      # L W = p exactly (it is, to rounding)
    LB = L @ B
    if abs(LB) <= 64 * np.finfo(float).eps * np.abs(L * B).sum():
        LB = 0.0                             # zero by construction: the motor torque cancels
    # z' = -p z - (p L + L A) y - L B u, exact for y, u held over T
    a_z = np.exp(-pole * T)
    g = -np.expm1(-pole * T) / pole
    g_y = -g * (pole * L + L @ A)
    g_u = -g * LB
    return dict(T=T, A=A, B=B, W=W, K=K, Ad=Ad, Bd=Bd.ravel(), Kd=Kd, L=L, a_z=a_z, g_y=g_y,
                g_u=g_u)


# --- sensors as the DSP reads them (noise and bias off) ---------------------------------------

def round_half_away(v):
    """Rust's f64::round (halves away from zero); Python's round() is banker's."""
    r = math.trunc(v)
    if abs(v - r) >= 0.5:
        r += math.copysign(1.0, v)
    return r


def quantize(value, lsb_per_unit, bits):
    hi = 2 ** (bits - 1)
    return int(min(max(round_half_away(value * lsb_per_unit), -hi), hi - 1))


RAD_PER_COUNT = TAU / (ENC_COUNTS_PER_REV * P["n"])


def sensors(x, acc):
    """Raw words for state x = [phi, phi', theta, theta'] with accelerations acc = [phi'', theta'']:
    encoder count (n (phi - theta) on the motor shaft), gyro word, accelerometer x/z words."""
    phi, _, th, dth = x
    counts = math.floor((phi - th) / RAD_PER_COUNT)
    gyro = quantize(dth, GYRO_LSB_PER_RAD_S, GYRO_BITS)
    s, c = np.sin(th), np.cos(th)
    h = ACC_HEIGHT
    a_x = P["r"] * acc[0] + h * (acc[1] * c - dth ** 2 * s)
    a_z = -h * (acc[1] * s + dth ** 2 * c)
    f_x = a_x * c - (a_z + P["g"]) * s
    f_z = a_x * s + (a_z + P["g"]) * c
    return counts, gyro, quantize(f_x, ACC_LSB_PER_M_S2, ACC_BITS), \
        quantize(f_z, ACC_LSB_PER_M_S2, ACC_BITS)


# --- the firmware ---------------------------------------------------------------------------

class Firmware:
    """Sensing -> observer -> HFMC -> LQR, once per sample (firmware/src/controller)."""

    def __init__(self, d):
        self.d = d
        self.T = d["T"]
        # Scales as the rig announces them in Hello (integers on the wire)
        self.counts_per_rev = round(TAU / RAD_PER_COUNT)
        self.gyro_scale = round(1e9 / GYRO_LSB_PER_RAD_S) / 1e9
        self.acc_scale = round(1e9 / ACC_LSB_PER_M_S2) / 1e9
        self.started = False
        self.counts = 0
        self.theta = 0.0
        self.rel_rate = 0.0
        self.phi_dot = 0.0
        self.phi_ddot = 0.0
        self.bias_sum, self.bias_n, self.bias = 0.0, 0, 0.0
        self.observer_started = False
        self.z = 0.0
        self.phi_ref = 0.0

    def step(self, counts, gyro_raw, ax_raw, az_raw):
        T = self.T
        gyro = gyro_raw * self.gyro_scale
        calibrating = self.bias_n < BIAS_SAMPLES
        if calibrating:
            self.bias_sum += gyro
            self.bias_n += 1
            if self.bias_n == BIAS_SAMPLES:
                self.bias = self.bias_sum / self.bias_n
        theta_dot = gyro - self.bias
        # accelerometer, minus the axle's own acceleration r phi'' (last sample's estimate)
        a_axle = P["r"] * self.phi_ddot
        fx = ax_raw * self.acc_scale - a_axle * np.cos(self.theta)
        fz = az_raw * self.acc_scale - a_axle * np.sin(self.theta)
        theta_acc = np.arctan2(-fx, fz)
        if not self.started:
            self.started = True
            self.counts = counts
            self.theta = theta_acc
            delta = 0
        else:
            a = COMPLEMENTARY_TAU / (COMPLEMENTARY_TAU + T)
            self.theta = a * (self.theta + theta_dot * T) + (1.0 - a) * theta_acc
            delta = counts - self.counts
            self.counts = counts
        per_count = TAU / self.counts_per_rev
        rel = self.counts * per_count                     # phi - theta
        self.rel_rate += T / (RATE_FILTER_TAU + T) * (delta * per_count / T - self.rel_rate)
        phi_dot = self.rel_rate + theta_dot
        if self.bias_n > 1:
            c = T / (AXLE_ACCEL_TAU + T)
            self.phi_ddot += c * ((phi_dot - self.phi_dot) / T - self.phi_ddot)
        self.phi_dot = phi_dot
        y = np.array([rel + self.theta, phi_dot, self.theta, theta_dot])

        d = self.d
        if not self.observer_started:
            self.observer_started = True
            self.z = -(d["L"] @ y)                         # start from F_hat = 0
        f_hat = self.z + d["L"] @ y
        a = abs(f_hat)
        lo, hi = DEAD_ZONE
        f_dz = 0.0 if a <= lo else (f_hat if a >= hi else math.copysign(hi * (a - lo) / (hi - lo),
                                                                         f_hat))
        self.phi_ref += H_GAIN * f_dz * T
        e = y - np.array([self.phi_ref, 0.0, 0.0, 0.0])
        u = -(d["Kd"] @ e)
        v = min(max(u, -P["V_max"]), P["V_max"])
        self.z = d["a_z"] * self.z + d["g_y"] @ y + d["g_u"] * v
        # what goes on the wire: mV (0 while calibrating), mN, urad
        mv = 0 if calibrating else int(round_half_away(v * 1000.0))
        return (mv, int(round_half_away(f_hat * 1000.0)), int(round_half_away(self.theta * 1e6)),
                int(round_half_away(self.phi_ref * 1e6)))


# --- the run ----------------------------------------------------------------------------------

SERIES_COLUMNS = ["t", "phi", "phi_dot", "theta", "theta_dot", "theta_hat", "fd_true", "fd_hat",
                  "voltage", "phi_ref"]


def simulate(duration_s, d, mass_solve="cramer"):
    """The lockstep run. Returns (figures, series): the series has one row per sample, the
    columns SERIES_COLUMNS, telemetry as the rig decodes it (mV, mN, urad)."""
    global solve_mass
    solve_mass = SOLVERS[mass_solve]
    T = d["T"]
    steps = int(round(duration_s * RATE_HZ))
    fw = Firmware(d)
    x = np.zeros(4)
    acc = np.zeros(2)                 # accelerations of the last step's end (0 before the first)
    series = np.empty((steps, len(SERIES_COLUMNS)))

    t0 = time.perf_counter()
    # Gyro-bias calibration: the firmware flags its first BIAS_SAMPLES replies; the rig does
    # not apply them and holds the plant at t = 0, resending the same state.
    for _ in range(BIAS_SAMPLES):
        fw.step(*sensors(x, acc))
    for k in range(steps):
        t = k * T
        mv, fd_hat_mn, theta_hat_urad, phi_ref_urad = fw.step(*sensors(x, acc))
        v = min(max(mv / 1e3, -P["V_max"]), P["V_max"])
        force, moment = push(t)
        series[k] = (t, x[0], x[1], x[2], x[3], theta_hat_urad / 1e6, force, fd_hat_mn / 1e3, v,
                     phi_ref_urad / 1e6)
        for _ in range(SUBSTEPS):
            x = rk4(x, T / SUBSTEPS, v, force, moment)
        acc = rates(x, v, force, moment)[[1, 3]]
        if abs(x[2]) >= FALL_ANGLE:
            raise RuntimeError(f"the robot fell at t = {t + T:.3f} s")
    wall = time.perf_counter() - t0

    theta, phi = series[:, 3], series[:, 1]
    fd_err = series[:, 7] - series[:, 6]
    return dict(
        max_tilt_rad=float(np.max(np.abs(theta))),
        final_phi_rad=float(phi[-1]),
        max_abs_phi_rad=float(np.max(np.abs(phi))),
        fd_error_rms_n=float(np.sqrt(np.mean(fd_err ** 2))),
        steps=steps,
        wall_s=wall,
        ns_per_step=wall / steps * 1e9,
        real_time_factor=duration_s / wall,
    ), series


# --- self-test ---------------------------------------------------------------------------------

def self_test():
    d = design()
    A, B, W = d["A"], d["B"], d["W"]
    fails = []

    def check(name, got, want, tol):
        got, want = np.asarray(got, float), np.asarray(want, float)
        ok = bool(np.all(np.abs(got - want) <= tol))
        print(f"{'ok  ' if ok else 'FAIL'} {name}: {np.array2string(got, precision=5)}"
              f" vs {np.array2string(want, precision=5)} (tol {tol})")
        if not ok:
            fails.append(name)

    # docs/model.md, "Figures this set gives"
    check("alpha", C["alpha"], 19.6, 5e-3)
    check("beta", C["beta"], 19.48, 5e-3)
    check("A", A, [[0, 1, 0, 0], [0, -34.37, -24.13, 34.37], [0, 0, 0, 1],
                   [0, 11.35, 21.60, -11.35]], 6e-3)
    check("B", B, [0, 34.575, 0, -11.42], 6e-3)
    check("W", W, [0, -0.0032, 0, -0.1465], 6e-5)
    Af, Bf, Wf = jacobian_fd()
    check("A == Jacobian of the nonlinear model", A, Af, 1e-6)
    check("B == Jacobian", B, Bf, 1e-6)
    check("W == Jacobian", W, Wf, 1e-6)
    poles = np.sort(np.linalg.eigvals(A).real)[::-1]
    check("open-loop poles", poles, [3.318, 0.0, -3.070, -45.967], 1e-3)
    # README.md / firmware/src/design/mod.rs: Q = diag(100, 7.3, 1, 1), R = 1
    check("K (continuous LQR)", d["K"], [-10.0, -9.453, -132.38, -34.71], 6e-3)
    cl = np.linalg.eigvals(A - np.outer(B, d["K"]))
    cl = cl[np.argsort(-cl.real)]
    check("closed-loop poles (re)", cl.real, [-3.32, -3.63, -3.63, -104.7],
          [6e-3, 6e-3, 6e-3, 0.06])   # README prints -104.7
    check("closed-loop poles (|im|)", np.abs(cl.imag), [0, 0.63, 0.63, 0], 6e-3)
    # K_d -> K as T -> 0; at 1 kHz the gain differs by O(T) (about 3 % on K_theta)
    check("K_d close to K (1 kHz)", d["Kd"] / d["K"], np.ones(4), 0.05)
    check("K_d -> K (100 kHz)", design(rate_hz=100_000)["Kd"] / d["K"], np.ones(4), 1e-3)
    # `wiprig design --json` (Rust: structured doubling on its own ZOH model) at 1 kHz
    check("K_d (1 kHz) == ours", d["Kd"] / np.array([-9.658572361162026, -9.169088815863802,
                                                      -128.11767936547744, -33.55335194284161]),
          np.ones(4), 1e-9)
    check("discrete closed loop stable", np.max(np.abs(np.linalg.eigvals(
        d["Ad"] - np.outer(d["Bd"], d["Kd"])))) < 1.0, True, 0)
    # docs/model.md, observer table: moment gain at p = 20
    check("L (moment, p = 20)", d["L"], [0, -44.76, 0, -135.53], 6e-3)
    check("L W = p", d["L"] @ W, OBSERVER_POLE, 1e-9)
    check("L B = 0 (motor constants drop out)", d["g_u"], 0.0, 0.0)
    # steady lean per 0.5 kg weight at d: ~3.04 deg; phi shift ~ -0.70 rad (continuous K)
    F = 0.5 * P["g"]
    Acl = A - np.outer(B, d["K"])
    xss = np.linalg.solve(Acl, -W * F)
    check("lean per 0.5 kg weight (deg)", np.degrees(xss[2]), 3.04, 0.01)
    check("phi shift per 0.5 kg weight (rad)", xss[0], -0.70, 0.005)
    print("self-test:", "FAILED " + ", ".join(fails) if fails else "passed")
    return not fails


# Agreement needed before a speed ratio means anything (relative to ours)
TOLERANCE = {"max_tilt_rad": 0.01, "final_phi_rad": 0.02}
REPORTED = ["max_tilt_rad", "final_phi_rad", "max_abs_phi_rad", "fd_error_rms_n"]


def compare(peer, ours_path):
    """Holds the peer's figures against `wiprig run ... --json FILE` (its first run)."""
    with open(ours_path) as f:
        ours = json.load(f)["runs"][0]["metrics"]
    ok = True
    rows = {}
    for name in REPORTED:
        a, b = ours[name], peer[name]
        rel = abs(b - a) / abs(a) if a else abs(b - a)
        tol = TOLERANCE.get(name)
        good = tol is None or rel <= tol
        ok &= good
        rows[name] = dict(ours=a, peer=b, rel_diff=rel, tolerance=tol, agrees=good)
    return ok, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="run length (s), default 60")
    ap.add_argument("--json", metavar="FILE", nargs="?", const="-",
                    help="the figures are always printed as JSON; with FILE also written there")
    ap.add_argument("--csv", metavar="FILE", help="write the per-sample series as CSV")
    ap.add_argument("--mass-solve", choices=sorted(SOLVERS), default="cramer",
                    help="how the 2x2 mass matrix is solved: Cramer's rule written out "
                    "(default) or np.linalg.solve (LAPACK LU: ~1.6x slower, last-bit rounding "
                    "differs from ours)")
    ap.add_argument("--compare", metavar="OURS_JSON",
                    help="hold the figures against `wiprig run ... --json OURS_JSON` (max tilt "
                    "within 1 %%, final phi within 2 %%); exit 1 if they disagree")
    ap.add_argument("--self-test", action="store_true",
                    help="check linearization, K, K_d and L against docs/model.md and exit")
    args = ap.parse_args(argv)
    if args.self_test:
        return 0 if self_test() else 1
    d = design()
    out, series = simulate(args.duration, d, args.mass_solve)
    if args.csv:
        np.savetxt(args.csv, series, delimiter=",", header=",".join(SERIES_COLUMNS),
                   comments="", fmt="%.17g")
    agrees = True
    if args.compare:
        agrees, out["agreement"] = compare(out, args.compare)
        out["agrees"] = agrees
    text = json.dumps(out, indent=2)
    print(text)
    if args.json and args.json != "-":
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0 if agrees else 1


if __name__ == "__main__":
    sys.exit(main())
