//! Sensor processing from the raw counts the DSP reads: wheel angle and rate from the encoders,
//! pitch from a complementary filter of gyro and accelerometer, and the gyro bias estimate.

/// Scales and filter settings. The scales come from the rig's `Hello` (they describe the
/// emulated hardware); the filter constants are the firmware's own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensingConfig {
    /// Encoder counts per wheel revolution relative to the body (gearing and quadrature
    /// included). The encoders sit on the body, so they measure phi - theta, not phi.
    pub counts_per_wheel_rev: f64,
    /// +1 or -1 per encoder (left, right): boards wire one motor mirrored.
    pub encoder_sign: [f64; 2],
    /// Gyro scale, rad/s per LSB.
    pub gyro_rad_s_per_lsb: f64,
    /// Accelerometer scale, m/s^2 per LSB (both axes).
    pub accel_m_s2_per_lsb: f64,
    /// Complementary-filter time constant (s): below 1/tau the accelerometer wins (no gyro
    /// drift), above it the gyro wins (no sensitivity to the body's own acceleration). A human
    /// push accelerates the robot for about a second, and the accelerometer then reads
    /// theta - a_x/g, off by tenths of a radian: with tau = 0.5 s the estimate is dragged so far
    /// that HFMC lets the robot tip to 0.53 rad under the reference push; 2 s keeps it at 0.30.
    pub complementary_tau_s: f64,
    /// Low-pass time constant of the wheel-rate difference quotient (s): one encoder count per
    /// sample is a rate step of 2 pi / (counts * T), far too coarse unfiltered.
    pub rate_filter_tau_s: f64,
    /// Samples averaged at start to estimate the gyro bias (the robot is at rest on average).
    pub bias_calibration_samples: u32,
    /// Wheel radius (m) for removing the axle's own acceleration, r phi'', from the
    /// accelerometer before it is read as tilt; 0 disables it. Under a push the robot
    /// accelerates for about a second and the uncompensated accelerometer reads
    /// theta - a_x/g, tenths of a radian off.
    pub wheel_radius_m: f64,
    /// Low-pass time constant of the wheel-acceleration estimate (s): it is the derivative of
    /// an encoder rate, far too noisy raw.
    pub axle_accel_tau_s: f64,
}

impl Default for SensingConfig {
    fn default() -> Self {
        Self {
            counts_per_wheel_rev: 4.0 * 1024.0 * 14.0,
            encoder_sign: [1.0, 1.0],
            gyro_rad_s_per_lsb: 1e-3,
            accel_m_s2_per_lsb: 9.81 / 1000.0,
            complementary_tau_s: 2.0,
            rate_filter_tau_s: 0.004,
            bias_calibration_samples: 200,
            wheel_radius_m: 0.0,
            axle_accel_tau_s: 0.05,
        }
    }
}

/// Raw readings of one sample, as on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RawSample {
    pub encoder_left: i32,
    pub encoder_right: i32,
    pub gyro: i16,
    pub accel_x: i16,
    pub accel_z: i16,
}

/// The state estimate handed to the observer and the state feedback.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StateEstimate {
    /// [phi, phi', theta, theta'] (rad, rad/s).
    pub x: [f64; 4],
    /// Still averaging the gyro bias.
    pub calibrating: bool,
}

/// Filter state; reset at every start.
#[derive(Debug, Clone, Copy, Default)]
pub struct Sensing {
    started: bool,
    last_counts: [i32; 2],
    /// Unwrapped encoder counts since start (the wire carries wrapping i32).
    counts: [i64; 2],
    rel_rate: f64,
    theta: f64,
    bias_sum: f64,
    bias_n: u32,
    bias: f64,
    phi_dot: f64,
    phi_ddot: f64,
    /// `(theta bits, sin, cos)` of the last pitch whose sin/cos was needed: the controller
    /// asks for cos(theta[k]) for T_d_hat and the next sample's compensation needs both of
    /// the same value, so one `sincos` serves both.
    trig: Option<(u64, f64, f64)>,
}

/// The per-sample constants of [`Sensing::update`] for one configuration and period: the
/// divisions are done once (the same expressions, so the same bits as computing them inline).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensingCoefficients {
    pub dt: f64,
    pub per_count: f64,
    pub complementary_a: f64,
    pub rate_filter_b: f64,
    pub axle_accel_c: f64,
}

impl SensingCoefficients {
    pub fn new(cfg: &SensingConfig, dt: f64) -> Self {
        Self {
            dt,
            per_count: core::f64::consts::TAU / cfg.counts_per_wheel_rev,
            complementary_a: cfg.complementary_tau_s / (cfg.complementary_tau_s + dt),
            rate_filter_b: dt / (cfg.rate_filter_tau_s + dt),
            axle_accel_c: dt / (cfg.axle_accel_tau_s + dt),
        }
    }
}

impl Sensing {
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Processes one sample taken `dt` seconds after the previous one.
    pub fn update(&mut self, cfg: &SensingConfig, raw: &RawSample, dt: f64) -> StateEstimate {
        self.update_with(cfg, &SensingCoefficients::new(cfg, dt), raw)
    }

    /// `(sin, cos)` of the current pitch estimate, computed once per value.
    #[inline]
    pub fn sin_cos_theta(&mut self) -> (f64, f64) {
        let bits = self.theta.to_bits();
        match self.trig {
            Some((b, s, c)) if b == bits => (s, c),
            _ => {
                // libm's sincos runs the same kernels as its sin and cos: the same bits.
                let (s, c) = libm::sincos(self.theta);
                self.trig = Some((bits, s, c));
                (s, c)
            }
        }
    }

    /// [`update`](Self::update) with the constants precomputed (`k` from `cfg` and the period).
    pub fn update_with(
        &mut self,
        cfg: &SensingConfig,
        k: &SensingCoefficients,
        raw: &RawSample,
    ) -> StateEstimate {
        let dt = k.dt;
        let gyro = f64::from(raw.gyro) * cfg.gyro_rad_s_per_lsb;
        let calibrating = self.bias_n < cfg.bias_calibration_samples;
        if calibrating {
            self.bias_sum += gyro;
            self.bias_n += 1;
            if self.bias_n == cfg.bias_calibration_samples {
                self.bias = self.bias_sum / f64::from(self.bias_n);
            }
        }
        let theta_dot = gyro - self.bias;
        let fx = f64::from(raw.accel_x) * cfg.accel_m_s2_per_lsb;
        let fz = f64::from(raw.accel_z) * cfg.accel_m_s2_per_lsb;
        // The axle's horizontal acceleration r phi'' (world x) seen in body axes; what is left
        // is gravity and the body's own rotation about the axle.
        let a_axle = cfg.wheel_radius_m * self.phi_ddot;
        let (s_th, c_th) = self.sin_cos_theta();
        let (fx, fz) = (fx - a_axle * c_th, fz - a_axle * s_th);
        // At rest the accelerometer reads f = (-g sin theta, g cos theta) in body axes.
        let theta_acc = libm::atan2(-fx, fz);

        let raw_counts = [raw.encoder_left, raw.encoder_right];
        let per_count = k.per_count;
        if !self.started {
            self.started = true;
            // The counter's value is meaningful (zero where the robot was switched on), so
            // the unwrapped count starts from it, not from zero.
            self.last_counts = raw_counts;
            self.counts = [i64::from(raw_counts[0]), i64::from(raw_counts[1])];
            self.theta = theta_acc;
        } else {
            let a = k.complementary_a;
            self.theta = a * (self.theta + theta_dot * dt) + (1.0 - a) * theta_acc;
        }
        let mut delta = [0.0; 2];
        for i in 0..2 {
            // Wrapping difference: correct across the i32 wrap as long as fewer than 2^31
            // counts pass between two samples.
            let d = raw_counts[i].wrapping_sub(self.last_counts[i]);
            self.counts[i] += i64::from(d);
            delta[i] = f64::from(d) * cfg.encoder_sign[i];
        }
        self.last_counts = raw_counts;
        let mean_count = |c: [i64; 2]| {
            0.5 * (c[0] as f64 * cfg.encoder_sign[0] + c[1] as f64 * cfg.encoder_sign[1])
        };
        let rel = mean_count(self.counts) * per_count;
        let rel_rate_raw = 0.5 * (delta[0] + delta[1]) * per_count / dt;
        let b = k.rate_filter_b;
        self.rel_rate += b * (rel_rate_raw - self.rel_rate);

        // Wheel acceleration for the next sample's accelerometer compensation.
        let phi_dot = self.rel_rate + theta_dot;
        if self.bias_n > 1 {
            let c = k.axle_accel_c;
            self.phi_ddot += c * ((phi_dot - self.phi_dot) / dt - self.phi_ddot);
        }
        self.phi_dot = phi_dot;

        // Encoders measure the wheel relative to the body: phi = (phi - theta) + theta.
        let x = [
            rel + self.theta,
            self.rel_rate + theta_dot,
            self.theta,
            theta_dot,
        ];
        StateEstimate { x, calibrating }
    }

    /// The gyro bias estimate (rad/s), zero until calibration completes.
    pub fn gyro_bias(&self) -> f64 {
        self.bias
    }
}

#[cfg(test)]
mod trig_tests {
    /// The cache relies on libm's sincos giving exactly its sin and cos.
    #[test]
    fn libm_sincos_is_sin_and_cos() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = if i % 2 == 0 {
                ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 8.0
            } else {
                f64::from_bits(x)
            };
            let (s, c) = libm::sincos(v);
            assert_eq!(s.to_bits(), libm::sin(v).to_bits(), "{v}");
            assert_eq!(c.to_bits(), libm::cos(v).to_bits(), "{v}");
        }
    }
}
