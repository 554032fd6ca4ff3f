//! Nonlinear WIP + motor dynamics, stepped by fixed-step RK4 with explicit state and `dt`.
//!
//! Equations (docs/model.md, "Nonlinear plant"), with w = phi' - theta' the motor speed
//! relative to the body (per unit gear ratio) and T_m the total motor torque on the wheels:
//!
//! ```text
//! wheel: E11 phi'' + E12(theta) theta'' = T_m + M r l sin(theta) theta'^2 - F_d r
//! pitch: E12(theta) phi'' + E22 theta'' = -T_m + M g l sin(theta) - F_d d cos(theta)
//! T_m = alpha V - beta w                           (quasi-static armature current)
//! T_m = n K_t (i_l + i_r) - 2 n^2 b_m w,  L_a i' = V - R_m i - n K_e w   (with inductance)
//! ```
//!
//! The 2x2 mass matrix depends on theta, so it is solved (closed form, Cramer) at every
//! derivative evaluation. The push enters as a total force (wheel row, through r) and a moment
//! about the axle (pitch row, through cos(theta)); see [`Push`].

use crate::params::{Coefficients, Params};

/// Positions, rates and accelerations of the two degrees of freedom at one instant: what a sensor
/// needs to compute what it reads (the accelerometer needs the accelerations too).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kinematics {
    /// Absolute wheel angle (rad), positive rolling toward +x.
    pub phi: f64,
    pub phi_dot: f64,
    pub phi_ddot: f64,
    /// Pitch from vertical (rad), positive leaning toward +x.
    pub theta: f64,
    pub theta_dot: f64,
    pub theta_ddot: f64,
}

/// `sin` and `cos` of one pitch angle, remembered with the angle: the end state of a step is
/// the start of the next one and the instant the sensors read, so one evaluation serves the
/// step's last derivative, the sensor model and the next step's first RK4 stage (see
/// [`Plant::step_with`], [`crate::Sensors::sample_with`]). Reused only for the same angle, bit
/// for bit, so results never depend on whether a cached value was passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SinCos {
    pub theta: f64,
    pub sin: f64,
    pub cos: f64,
}

impl SinCos {
    /// Computes both (one `sincos` call on glibc; the same bits as `sin` and `cos`).
    #[inline]
    pub fn of(theta: f64) -> Self {
        let (sin, cos) = sin_cos(theta);
        Self { theta, sin, cos }
    }

    /// `self` if it was computed for exactly `theta` (same bits), else computed afresh.
    #[inline]
    pub fn for_angle(self, theta: f64) -> Self {
        if self.theta.to_bits() == theta.to_bits() {
            self
        } else {
            Self::of(theta)
        }
    }
}

/// `(sin x, cos x)`. On glibc one `sincos` call, which shares the argument reduction and
/// returns exactly what `sin` and `cos` return (glibc implements all three with the same
/// kernels); elsewhere the standard library's pair.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    unsafe extern "C" {
        fn sincos(x: f64, s: *mut f64, c: *mut f64);
    }
    let (mut s, mut c) = (0.0, 0.0);
    // SAFETY: glibc's sincos writes one f64 through each pointer, both valid locals.
    unsafe { sincos(x, &mut s, &mut c) };
    (s, c)
}

/// `(sin x, cos x)` (the standard library's; glibc targets use `sincos`).
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    x.sin_cos()
}

/// A horizontal disturbance acting on the body, in the paper's sign convention (positive toward -x).
/// Several forces at different heights sum to one total force (enters the wheel equation through
/// `r`) and one moment about the axle (enters the pitch equation through `cos(theta)`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Push {
    /// Total force F_d (N), positive toward -x.
    pub force_n: f64,
    /// Sum of F_i * h_i over the forces (N m), h_i measured from the axle.
    pub moment_nm: f64,
}

impl Push {
    /// One force applied at height `height_m` above the axle.
    pub fn at_height(force_n: f64, height_m: f64) -> Self {
        Self {
            force_n,
            moment_nm: force_n * height_m,
        }
    }
}

impl core::ops::Add for Push {
    type Output = Push;
    fn add(self, o: Push) -> Push {
        Push {
            force_n: self.force_n + o.force_n,
            moment_nm: self.moment_nm + o.moment_nm,
        }
    }
}

/// Why a step could not be taken. The plant never panics on bad numbers; it says which.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("dt must be finite and > 0 (got {0} s)")]
    BadTimeStep(f64),
    #[error("input `{0}` is not a finite number")]
    NonFiniteInput(&'static str),
    #[error(
        "state became non-finite at t = {0} s (integrator diverged: reduce dt or add substeps)"
    )]
    Diverged(f64),
}

/// How the plant is simulated (as opposed to what it is: [`Params`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantConfig {
    pub params: Params,
    /// RK4 substeps per [`Plant::step`]; the input is held over all of them (zero-order hold).
    pub substeps: u32,
    /// |theta| at which the body touches the floor: the robot has fallen (latched).
    pub fall_angle_rad: f64,
    /// Armature inductance per motor (H). `None`: currents follow the voltage instantly, the
    /// paper's model; `Some(L)`: each motor current is a state, L i' = V - R i - n K_e w.
    pub armature_inductance_h: Option<f64>,
}

impl PlantConfig {
    /// Default fall angle: a frame corner of the ~1 m reference robot touches the floor well
    /// before 90 deg; 75 deg is where nothing could recover it anyway with +-24 V.
    pub const DEFAULT_FALL_ANGLE_RAD: f64 = 75.0 * core::f64::consts::PI / 180.0;

    pub fn new(params: Params) -> Self {
        Self {
            params,
            substeps: 1,
            fall_angle_rad: Self::DEFAULT_FALL_ANGLE_RAD,
            armature_inductance_h: None,
        }
    }
}

/// The plant's full state. `current_a` is integrated only with armature inductance; without it,
/// it reports the quasi-static current of the last step (for telemetry).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantState {
    /// Simulated time (s), advanced by every step.
    pub t: f64,
    pub phi: f64,
    pub phi_dot: f64,
    pub theta: f64,
    pub theta_dot: f64,
    /// Armature current per motor (left, right), A.
    pub current_a: [f64; 2],
    /// The body has touched the floor (|theta| reached the fall angle). Latched.
    pub fallen: bool,
    /// Time at which it fell.
    pub fell_at_s: Option<f64>,
}

impl PlantState {
    /// At rest at the origin, except for the given pitch (rad).
    pub fn tilted(theta: f64) -> Self {
        Self {
            theta,
            ..Self::default()
        }
    }

    /// Positions and rates as `[phi, phi_dot, theta, theta_dot]` (the paper's state x).
    pub fn x(&self) -> [f64; 4] {
        [self.phi, self.phi_dot, self.theta, self.theta_dot]
    }
}

/// What drives the plant during one step (held constant over it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Commanded motor voltage (left, right), V. Saturated at +-V_max by the plant.
    pub voltage_v: [f64; 2],
    /// The disturbance acting on the body.
    pub push: Push,
    /// `false`: the H-bridge is off, the motor terminals are open and no current flows (no
    /// torque, no back-EMF braking). A DUT in its safe state usually commands 0 V instead,
    /// which brakes through R_m.
    pub amplifier_enabled: bool,
}

impl Default for Input {
    fn default() -> Self {
        Self {
            voltage_v: [0.0; 2],
            push: Push::default(),
            amplifier_enabled: true,
        }
    }
}

impl Input {
    /// Same voltage on both motors.
    pub fn voltage(v: f64) -> Self {
        Self {
            voltage_v: [v, v],
            ..Self::default()
        }
    }
}

/// What one step produced besides the new state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// State, rates and accelerations at the end of the step (for the sensor models).
    pub kinematics: Kinematics,
    /// The voltage actually applied after saturation (left, right), V.
    pub applied_voltage_v: [f64; 2],
    /// Whether either motor command was clipped at +-V_max this step.
    pub saturated: bool,
    /// sin/cos of `kinematics.theta`, for the sensors and the next step.
    pub trig: SinCos,
}

/// Integrator state vector: phi, phi', theta, theta', i_left, i_right.
type X = [f64; 6];

/// The emulated robot: immutable configuration plus precomputed coefficients. Stepping takes the
/// state explicitly, so one `Plant` can drive any number of independent runs.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    config: PlantConfig,
    c: Coefficients,
}

impl Plant {
    pub fn new(config: PlantConfig) -> Self {
        Self {
            c: config.params.coefficients(),
            config,
        }
    }

    pub fn reference() -> Self {
        Self::new(PlantConfig::new(Params::reference()))
    }

    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    pub fn params(&self) -> &Params {
        &self.config.params
    }

    /// Clips a command to the battery voltage. A NaN command (only possible from a buggy
    /// in-process DUT; the wire carries integers) is refused by [`Plant::step`].
    #[inline]
    fn saturate(&self, v: f64) -> f64 {
        v.clamp(-self.config.params.V_max, self.config.params.V_max)
    }

    /// Advances `state` by `dt` seconds with `input` held (zero-order hold), in
    /// `config.substeps` RK4 substeps, then applies ground contact.
    pub fn step(
        &self,
        state: &mut PlantState,
        dt: f64,
        input: &Input,
    ) -> Result<StepOutput, PlantError> {
        self.step_with(state, dt, input, None)
    }

    /// [`step`](Self::step), reusing `start` (typically the previous step's
    /// [`StepOutput::trig`]) for the first RK4 stage when it was computed for `state.theta`.
    /// Same result bit for bit as `step`, one `sincos` fewer.
    pub fn step_with(
        &self,
        state: &mut PlantState,
        dt: f64,
        input: &Input,
        start: Option<SinCos>,
    ) -> Result<StepOutput, PlantError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PlantError::BadTimeStep(dt));
        }
        if !input.voltage_v.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteInput("voltage_v"));
        }
        if !(input.push.force_n.is_finite() && input.push.moment_nm.is_finite()) {
            return Err(PlantError::NonFiniteInput("push"));
        }
        let v = [
            self.saturate(input.voltage_v[0]),
            self.saturate(input.voltage_v[1]),
        ];
        let saturated = v != input.voltage_v;
        let drive = Drive {
            v,
            push: input.push,
            enabled: input.amplifier_enabled,
        };

        // Without inductance the currents are not states: integrate 4 states, not 6 (a third
        // less work in the hot loop).
        let start = match start {
            Some(sc) => sc.for_angle(state.theta),
            None => SinCos::of(state.theta),
        };
        let (x, dx, trig) = match self.config.armature_inductance_h {
            None => {
                let x0 = [state.phi, state.phi_dot, state.theta, state.theta_dot];
                let (x, dx, trig) = self.integrate(state, x0, dt, &drive, start);
                (pad(x), pad(dx), trig)
            }
            Some(_) => {
                let mut x0 = [
                    state.phi,
                    state.phi_dot,
                    state.theta,
                    state.theta_dot,
                    state.current_a[0],
                    state.current_a[1],
                ];
                if !drive.enabled {
                    // Open terminals: the current is gone at once (no freewheel path modelled).
                    x0[4] = 0.0;
                    x0[5] = 0.0;
                }
                self.integrate(state, x0, dt, &drive, start)
            }
        };
        if !x.iter().all(|v| v.is_finite()) {
            return Err(PlantError::Diverged(state.t));
        }
        state.t += dt;
        state.phi = x[0];
        state.phi_dot = x[1];
        state.theta = x[2];
        state.theta_dot = x[3];
        state.current_a = self.currents(&x, &drive);
        Ok(StepOutput {
            kinematics: Kinematics {
                phi: x[0],
                phi_dot: x[1],
                phi_ddot: dx[1],
                theta: x[2],
                theta_dot: x[3],
                theta_ddot: dx[3],
            },
            applied_voltage_v: v,
            saturated,
            trig,
        })
    }

    /// `config.substeps` RK4 substeps over `dt` with ground contact; returns the final state and
    /// its derivative (the accelerations the sensors need) and the sin/cos of its pitch. `N`
    /// is 4 (quasi-static currents) or 6 (with the two armature currents). `start` is the
    /// sin/cos of `x[2]`.
    #[inline]
    fn integrate<const N: usize>(
        &self,
        state: &mut PlantState,
        mut x: [f64; N],
        dt: f64,
        drive: &Drive,
        start: SinCos,
    ) -> ([f64; N], [f64; N], SinCos) {
        let substeps = self.config.substeps.max(1);
        let h = dt / f64::from(substeps);
        let mut sc = start;
        for k in 0..substeps {
            if k > 0 {
                sc = SinCos::of(x[2]);
            }
            x = self.rk4(&x, h, drive, state.fallen, &sc);
            if !state.fallen && x[2].abs() >= self.config.fall_angle_rad {
                // Ground contact: the body comes to rest on the floor. The impact is inelastic
                // (no bounce) and the pitch stays pinned from now on.
                x[2] = self.config.fall_angle_rad.copysign(x[2]);
                x[3] = 0.0;
                state.fallen = true;
                state.fell_at_s = Some(state.t + h * f64::from(k + 1));
            }
        }
        let end = SinCos::of(x[2]);
        let dx = self.derivative_sc(&x, drive, state.fallen, &end);
        (x, dx, end)
    }

    /// One RK4 step from `x`; `sc` is the sin/cos of `x[2]`.
    #[inline]
    fn rk4<const N: usize>(
        &self,
        x: &[f64; N],
        h: f64,
        drive: &Drive,
        fallen: bool,
        sc: &SinCos,
    ) -> [f64; N] {
        let k1 = self.derivative_sc(x, drive, fallen, sc);
        let k2 = self.derivative(&axpy(x, 0.5 * h, &k1), drive, fallen);
        let k3 = self.derivative(&axpy(x, 0.5 * h, &k2), drive, fallen);
        let k4 = self.derivative(&axpy(x, h, &k3), drive, fallen);
        let mut out = *x;
        for i in 0..N {
            out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        out
    }

    /// Motor currents (per motor) for the given integrator state.
    #[inline]
    fn currents(&self, x: &X, drive: &Drive) -> [f64; 2] {
        if !drive.enabled {
            return [0.0; 2];
        }
        if self.config.armature_inductance_h.is_some() {
            return [x[4], x[5]];
        }
        let p = &self.config.params;
        let emf = p.n * p.K_e * (x[1] - x[3]);
        [(drive.v[0] - emf) / p.R_m, (drive.v[1] - emf) / p.R_m]
    }

    /// Total motor torque on the wheels (N m) and current derivatives (A/s).
    #[inline]
    fn motor<const N: usize>(&self, x: &[f64; N], drive: &Drive) -> (f64, [f64; 2]) {
        let p = &self.config.params;
        let w = x[1] - x[3];
        let friction = 2.0 * p.n * p.n * p.b_m * w;
        if !drive.enabled {
            return (-friction, [0.0; 2]);
        }
        match self.config.armature_inductance_h {
            None => {
                let v_mean = 0.5 * (drive.v[0] + drive.v[1]);
                (self.c.alpha * v_mean - self.c.beta * w, [0.0; 2])
            }
            Some(l) => {
                // Only reached with N = 6 (the currents are states).
                let (i_l, i_r) = (
                    x.get(4).copied().unwrap_or(0.0),
                    x.get(5).copied().unwrap_or(0.0),
                );
                let emf = p.n * p.K_e * w;
                let di = [
                    (drive.v[0] - p.R_m * i_l - emf) / l,
                    (drive.v[1] - p.R_m * i_r - emf) / l,
                ];
                (p.n * p.K_t * (i_l + i_r) - friction, di)
            }
        }
    }

    /// dx/dt of the full nonlinear model.
    #[inline]
    fn derivative<const N: usize>(&self, x: &[f64; N], drive: &Drive, fallen: bool) -> [f64; N] {
        self.derivative_sc(x, drive, fallen, &SinCos::of(x[2]))
    }

    /// [`derivative`](Self::derivative) with the sin/cos of `x[2]` given.
    #[inline]
    fn derivative_sc<const N: usize>(
        &self,
        x: &[f64; N],
        drive: &Drive,
        fallen: bool,
        sc: &SinCos,
    ) -> [f64; N] {
        let c = &self.c;
        let (torque, di) = self.motor(x, drive);
        let (s, co) = (sc.sin, sc.cos);
        let f = drive.push.force_n;
        let r = self.config.params.r;
        // Right-hand sides of the wheel and pitch rows.
        let rhs_phi = torque + c.mrl * s * x[3] * x[3] - f * r;
        if fallen {
            // Pitch pinned by the floor: one degree of freedom left, the wheel.
            return rates_of(x, 0.0, rhs_phi / c.e11, 0.0, di);
        }
        let rhs_theta = -torque + c.mgl * s - drive.push.moment_nm * co;
        let e12 = c.mrl * co - c.n2jm;
        // Cramer's rule with one division (the mass matrix is positive definite: det > 0).
        let inv_det = 1.0 / (c.e11 * c.e22 - e12 * e12);
        let phi_dd = (c.e22 * rhs_phi - e12 * rhs_theta) * inv_det;
        let theta_dd = (c.e11 * rhs_theta - e12 * rhs_phi) * inv_det;
        rates_of(x, x[3], phi_dd, theta_dd, di)
    }

    /// dx/dt of `[phi, phi', theta, theta']` under `voltage` (same on both motors, *not*
    /// saturated) and `push`, with quasi-static currents: the exact function the paper's A, B,
    /// W linearize. Used by [`crate::linearize`] and by model-validation tooling.
    pub fn rates(&self, x: [f64; 4], voltage: f64, push: Push) -> [f64; 4] {
        let plant = Plant::new(PlantConfig {
            armature_inductance_h: None,
            ..self.config
        });
        let drive = Drive {
            v: [voltage; 2],
            push,
            enabled: true,
        };
        plant.derivative(&x, &drive, false)
    }

    /// Mechanical energy (J): kinetic 1/2 q'^T E(theta) q' plus the body's potential M g l cos
    /// theta (axle height as zero; the wheels' potential is constant), plus the magnetic energy
    /// in the armatures when inductance is modelled.
    pub fn energy(&self, s: &PlantState) -> f64 {
        let c = &self.c;
        let e12 = c.mrl * s.theta.cos() - c.n2jm;
        let kinetic = 0.5 * c.e11 * s.phi_dot * s.phi_dot
            + e12 * s.phi_dot * s.theta_dot
            + 0.5 * c.e22 * s.theta_dot * s.theta_dot;
        let magnetic = match self.config.armature_inductance_h {
            Some(l) => 0.5 * l * (s.current_a[0].powi(2) + s.current_a[1].powi(2)),
            None => 0.0,
        };
        kinetic + c.mgl * s.theta.cos() + magnetic
    }
}

/// The held input of one step, after saturation.
#[derive(Debug, Clone, Copy)]
struct Drive {
    v: [f64; 2],
    push: Push,
    enabled: bool,
}

#[inline]
fn axpy<const N: usize>(x: &[f64; N], a: f64, k: &[f64; N]) -> [f64; N] {
    let mut out = *x;
    for i in 0..N {
        out[i] += a * k[i];
    }
    out
}

/// dx/dt from the rates and accelerations (and, with N = 6, the current derivatives `di`).
#[inline]
fn rates_of<const N: usize>(
    x: &[f64; N],
    theta_dot: f64,
    phi_dd: f64,
    theta_dd: f64,
    di: [f64; 2],
) -> [f64; N] {
    let mut out = [0.0; N];
    out[0] = x[1];
    out[1] = phi_dd;
    out[2] = theta_dot;
    out[3] = theta_dd;
    for (o, d) in out.iter_mut().skip(4).zip(di) {
        *o = d;
    }
    out
}

/// A 4-state vector as the 6-state layout (currents 0: they are not states then).
#[inline]
fn pad(x: [f64; 4]) -> X {
    [x[0], x[1], x[2], x[3], 0.0, 0.0]
}
