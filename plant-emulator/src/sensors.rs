//! Sensors emulated at the raw level the DSP sees: quadrature counts, gyro and accelerometer
//! words.
//!
//! The rig must feed the device under test exactly what its peripherals would deliver, because
//! the interesting bugs live there: the count wrap, the gear ratio in the encoder scale, the ADC
//! quantization and saturation, gyro bias drift, and the accelerometer's sensitivity to the body's
//! own acceleration (which is why the firmware needs a complementary filter and cannot just take
//! `atan2` of the accelerometer). Every sensor reads the *true* [`Kinematics`] of one instant; the
//! caller samples at the DUT's rate and passes that rate in, because white-noise sigma per sample
//! depends on it.
//!
//! Conventions (see `docs/model.md`): `phi` is the absolute wheel angle, `theta` the
//! pitch, both positive toward +x. The encoders sit on the body, so they measure the wheel angle
//! relative to the body, `phi - theta` (times the gear ratio `n` on the motor shaft). Body axes:
//! `x_b = (cos theta, -sin theta)` (forward along the body's "floor"), `z_b = (sin theta, cos theta)`
//! (up along the body). The accelerometer reads specific force `f = a_point - g_vec` with
//! `g_vec = (0, -g)`, so at rest upright it reads `(0, +g)`.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::dynamics::{Kinematics, SinCos};
use crate::rng::{NoiseRng, stream};

/// A configuration value out of range. `field` is the dotted path (`gyro.bits`), so a campaign
/// author can find it in the file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("sensors.{field}: {reason}")]
pub struct SensorConfigError {
    pub field: &'static str,
    pub reason: String,
}

fn invalid(field: &'static str, reason: impl Into<String>) -> SensorConfigError {
    SensorConfigError {
        field,
        reason: reason.into(),
    }
}

fn check_positive(field: &'static str, v: f64) -> Result<(), SensorConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and > 0 (got {v})")))
    }
}

fn check_non_negative(field: &'static str, v: f64) -> Result<(), SensorConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and >= 0 (got {v})")))
    }
}

fn check_finite(field: &'static str, v: f64) -> Result<(), SensorConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite (got {v})")))
    }
}

fn check_bits(field: &'static str, bits: u8) -> Result<(), SensorConfigError> {
    if (2..=16).contains(&bits) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be in 2..=16 (got {bits})")))
    }
}

/// Which shaft the encoder disk is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EncoderMounting {
    /// On the motor shaft: reads `n (phi - theta)`. The usual build (the paper's robot): `n` times
    /// the resolution for free, and the firmware must divide by the gear ratio.
    #[default]
    Motor,
    /// On the wheel axle (still fixed to the body): reads `phi - theta`.
    Wheel,
}

/// One wheel's encoder wiring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderChannel {
    /// Count down when rolling forward. Real boards mount one motor mirrored, so one channel is
    /// usually inverted and the firmware must know which.
    pub invert: bool,
    /// Counter value at `phi - theta = 0` (quadrature counts). A counter is not zeroed at power-up;
    /// a large offset (near `i32::MAX`) also exercises the DUT's wrap handling from the start.
    pub offset_counts: i64,
}

/// Left or right wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wheel {
    Left,
    Right,
}

/// Quadrature encoders on both wheels. The plant is planar, so both read the same motion; they
/// differ only by wiring ([`EncoderChannel`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// Quadrature counts per revolution of the shaft the disk is on (4 x lines). Default 4096
    /// (a 1024-line encoder decoded x4, as on the F2808's eQEP).
    pub counts_per_rev: u32,
    pub mounting: EncoderMounting,
    pub left: EncoderChannel,
    pub right: EncoderChannel,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            counts_per_rev: 4096,
            mounting: EncoderMounting::Motor,
            left: EncoderChannel::default(),
            right: EncoderChannel::default(),
        }
    }
}

impl EncoderConfig {
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        if self.counts_per_rev == 0 {
            return Err(invalid("encoder.counts_per_rev", "must be > 0"));
        }
        Ok(())
    }

    fn channel(&self, wheel: Wheel) -> &EncoderChannel {
        match wheel {
            Wheel::Left => &self.left,
            Wheel::Right => &self.right,
        }
    }

    /// Encoder shaft revolutions per revolution of the wheel relative to the body.
    pub fn shaft_ratio(&self, n_gear: f64) -> f64 {
        match self.mounting {
            EncoderMounting::Motor => n_gear,
            EncoderMounting::Wheel => 1.0,
        }
    }

    /// Relative wheel angle `phi - theta` per count (rad), gear ratio included.
    pub fn rad_per_count(&self, n_gear: f64) -> f64 {
        TAU / (f64::from(self.counts_per_rev) * self.shaft_ratio(n_gear))
    }

    /// Unwrapped counter value: the floor of the continuous count, as a quadrature decoder that
    /// increments on every edge holds it (the count changes exactly when an edge is crossed, so
    /// the reading lags the true angle by up to one count in the counting direction).
    pub fn counts(&self, wheel: Wheel, k: &Kinematics, n_gear: f64) -> i64 {
        let ch = self.channel(wheel);
        let sign = if ch.invert { -1.0 } else { 1.0 };
        let c = sign * (k.phi - k.theta) / self.rad_per_count(n_gear);
        (c.floor() as i64).wrapping_add(ch.offset_counts)
    }

    /// Inverse of [`counts`](Self::counts): the relative wheel angle `phi - theta` (rad) for an
    /// unwrapped counter value, within one count of the truth.
    pub fn relative_angle_rad(&self, wheel: Wheel, counts: i64, n_gear: f64) -> f64 {
        let ch = self.channel(wheel);
        let sign = if ch.invert { -1.0 } else { 1.0 };
        sign * counts.wrapping_sub(ch.offset_counts) as f64 * self.rad_per_count(n_gear)
    }
}

/// Extends an unwrapped count with a new raw 32-bit reading, the way the DUT must: the counter
/// wraps modulo 2^32 on the wire, so only differences are meaningful. Correct as long as the
/// motion between two readings is under 2^31 counts (at 4096 counts/rev and n = 14 that is
/// ~37000 wheel revolutions per sample).
pub fn unwrap_counts(prev_unwrapped: i64, raw: i32) -> i64 {
    prev_unwrapped.wrapping_add(i64::from(raw.wrapping_sub(prev_unwrapped as i32)))
}

/// Rate gyro on the body pitch axis: reads `theta_dot`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroConfig {
    /// Sensitivity, LSB per rad/s. Default 7505.75, i.e. 131 LSB/(deg/s): a ±250 deg/s, 16-bit
    /// MEMS gyro, whose full scale (4.37 rad/s) covers a robot recovering from a push. (A short
    /// decimal on purpose: it survives a JSON round trip exactly, so a stored config replays bit
    /// for bit.)
    pub lsb_per_rad_s: f64,
    /// Zero-rate offset (rad/s), added before quantization. Default 0: a campaign adds bias on
    /// purpose to test the DUT's filter, so default runs isolate the controller.
    pub bias_rad_s: f64,
    /// White-noise density, (rad/s)/sqrt(Hz). Default 8.7e-5 (0.005 (deg/s)/sqrt(Hz)), a typical
    /// MEMS gyro; at 1 kHz that is about 2 mrad/s (15 LSB) per sample.
    pub noise_density_rad_s_per_rthz: f64,
    /// Output word width (signed), 2..=16. Default 16.
    pub bits: u8,
    /// Optional analog full-scale (rad/s): the reading clips here if that is tighter than the
    /// word's range. `None` = the word range alone (`2^(bits-1) / lsb_per_rad_s`).
    pub full_scale_rad_s: Option<f64>,
}

impl Default for GyroConfig {
    fn default() -> Self {
        Self {
            lsb_per_rad_s: 7505.75,
            bias_rad_s: 0.0,
            noise_density_rad_s_per_rthz: 8.7e-5,
            bits: 16,
            full_scale_rad_s: None,
        }
    }
}

impl GyroConfig {
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        check_positive("gyro.lsb_per_rad_s", self.lsb_per_rad_s)?;
        check_finite("gyro.bias_rad_s", self.bias_rad_s)?;
        check_non_negative(
            "gyro.noise_density_rad_s_per_rthz",
            self.noise_density_rad_s_per_rthz,
        )?;
        check_bits("gyro.bits", self.bits)?;
        if let Some(fs) = self.full_scale_rad_s {
            check_positive("gyro.full_scale_rad_s", fs)?;
        }
        Ok(())
    }

    /// Raw word for a rate (rad/s) that already includes bias and noise: clip, round, saturate.
    pub fn quantize(&self, rate_rad_s: f64) -> i16 {
        quantize(
            clip(rate_rad_s, self.full_scale_rad_s),
            self.lsb_per_rad_s,
            self.bits,
        )
    }

    /// Raw word -> rad/s (what the firmware computes; the bias is unknown to it and stays in).
    pub fn to_rad_s(&self, raw: i16) -> f64 {
        f64::from(raw) / self.lsb_per_rad_s
    }
}

/// Two-axis accelerometer on the body, `mount_height_m` above the axle, axes `x_b`, `z_b`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AccelConfig {
    /// Height of the sensor above the axle along the body axis (m). Default 0.25: on the
    /// electronics board below the CG. The higher it sits, the more the pitch acceleration
    /// pollutes the tilt it implies.
    pub mount_height_m: f64,
    /// Sensitivity, LSB per m/s^2. Default 100: an analog ±2 g part through the F2808's 12-bit
    /// ADC, centred at mid-scale (±2048 LSB = ±20.48 m/s^2).
    pub lsb_per_m_s2: f64,
    /// Offset of the body-x axis (m/s^2). Default 0.
    pub bias_x_m_s2: f64,
    /// Offset of the body-z axis (m/s^2). Default 0.
    pub bias_z_m_s2: f64,
    /// White-noise density per axis, (m/s^2)/sqrt(Hz). Default 1.5e-3 (about 150 ug/sqrt(Hz)),
    /// i.e. 0.034 m/s^2 (3 LSB) per sample at 1 kHz.
    pub noise_density_m_s2_per_rthz: f64,
    /// Signed word width, 2..=16. Default 12 (the F2808 ADC).
    pub bits: u8,
    /// Optional analog full-scale per axis (m/s^2), applied before the word range.
    pub full_scale_m_s2: Option<f64>,
}

impl Default for AccelConfig {
    fn default() -> Self {
        Self {
            mount_height_m: 0.25,
            lsb_per_m_s2: 100.0,
            bias_x_m_s2: 0.0,
            bias_z_m_s2: 0.0,
            noise_density_m_s2_per_rthz: 1.5e-3,
            bits: 12,
            full_scale_m_s2: None,
        }
    }
}

impl AccelConfig {
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        check_finite("accel.mount_height_m", self.mount_height_m)?;
        check_positive("accel.lsb_per_m_s2", self.lsb_per_m_s2)?;
        check_finite("accel.bias_x_m_s2", self.bias_x_m_s2)?;
        check_finite("accel.bias_z_m_s2", self.bias_z_m_s2)?;
        check_non_negative(
            "accel.noise_density_m_s2_per_rthz",
            self.noise_density_m_s2_per_rthz,
        )?;
        check_bits("accel.bits", self.bits)?;
        if let Some(fs) = self.full_scale_m_s2 {
            check_positive("accel.full_scale_m_s2", fs)?;
        }
        Ok(())
    }

    /// Raw word for one axis (m/s^2, bias and noise included): clip, round, saturate.
    pub fn quantize(&self, f_m_s2: f64) -> i16 {
        quantize(
            clip(f_m_s2, self.full_scale_m_s2),
            self.lsb_per_m_s2,
            self.bits,
        )
    }

    /// Raw word -> m/s^2.
    pub fn to_m_s2(&self, raw: i16) -> f64 {
        f64::from(raw) / self.lsb_per_m_s2
    }
}

/// True specific force `[f_xb, f_zb]` (m/s^2) in body axes at height `h` above the axle, for
/// wheel radius `r` and gravity `g`. It includes the kinematic acceleration of the mounting point:
///
/// ```text
/// a_x = r phi'' + h (theta'' cos th - theta'^2 sin th)
/// a_z = -h (theta'' sin th + theta'^2 cos th)
/// f_xb = a_x cos th - (a_z + g) sin th
/// f_zb = a_x sin th + (a_z + g) cos th
/// ```
///
/// At rest `[-g sin th, g cos th]`; under axle acceleration the implied tilt is `~ th - a_x/g`.
pub fn specific_force_body(k: &Kinematics, r: f64, g: f64, h: f64) -> [f64; 2] {
    specific_force_body_sc(k, r, g, h, &SinCos::of(k.theta))
}

/// [`specific_force_body`] with the sin/cos of `k.theta` given.
#[inline]
fn specific_force_body_sc(k: &Kinematics, r: f64, g: f64, h: f64, sc: &SinCos) -> [f64; 2] {
    let (s, c) = (sc.sin, sc.cos);
    let w2 = k.theta_dot * k.theta_dot;
    let a_x = r * k.phi_ddot + h * (k.theta_ddot * c - w2 * s);
    let a_z = -h * (k.theta_ddot * s + w2 * c);
    [a_x * c - (a_z + g) * s, a_x * s + (a_z + g) * c]
}

/// Tilt implied by a specific-force reading, `atan2(-f_xb, f_zb)`: exact at rest, off by about
/// `-a_x/g` under horizontal acceleration.
pub fn tilt_from_specific_force(f_xb: f64, f_zb: f64) -> f64 {
    (-f_xb).atan2(f_zb)
}

/// Round to the nearest LSB and saturate at the signed range of `bits`
/// (`-2^(bits-1) ..= 2^(bits-1) - 1`), as an ADC or a digital sensor's output register does.
/// `bits` is clamped to 2..=16; NaN reads 0.
pub fn quantize(value: f64, lsb_per_unit: f64, bits: u8) -> i16 {
    let bits = bits.clamp(2, 16);
    let max = f64::from((1i32 << (bits - 1)) - 1);
    let min = -f64::from(1i32 << (bits - 1));
    (value * lsb_per_unit).round().clamp(min, max) as i16
}

fn clip(v: f64, full_scale: Option<f64>) -> f64 {
    match full_scale {
        Some(fs) => v.clamp(-fs, fs),
        None => v,
    }
}

/// Per-sample standard deviation of white noise with one-sided density `density` sampled at
/// `fs`: an ideal anti-alias filter at Nyquist passes bandwidth `fs/2`, so sigma = density *
/// sqrt(fs/2). Raising the sample rate makes each sample noisier, not the signal.
pub fn white_noise_sigma(density: f64, sample_rate_hz: f64) -> f64 {
    density * (sample_rate_hz.max(0.0) / 2.0).sqrt()
}

/// All sensors. Every section has defaults, so `{}` is a valid (default) configuration.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    pub encoder: EncoderConfig,
    pub gyro: GyroConfig,
    pub accel: AccelConfig,
}

impl SensorConfig {
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        self.encoder.validate()?;
        self.gyro.validate()?;
        self.accel.validate()
    }

    /// The defaults with every noise density and bias set to zero: readings are then the truth,
    /// quantized. For tests and for separating controller behaviour from sensor effects.
    pub fn noiseless() -> Self {
        let mut c = Self::default();
        c.gyro.noise_density_rad_s_per_rthz = 0.0;
        c.gyro.bias_rad_s = 0.0;
        c.accel.noise_density_m_s2_per_rthz = 0.0;
        c.accel.bias_x_m_s2 = 0.0;
        c.accel.bias_z_m_s2 = 0.0;
        c
    }

    /// The scales the DUT needs to interpret raw readings (sent in the protocol's Hello).
    pub fn scales(&self, n_gear: f64) -> SensorScales {
        let sign = |ch: &EncoderChannel| if ch.invert { -1 } else { 1 };
        SensorScales {
            encoder_counts_per_rev: self.encoder.counts_per_rev,
            encoder_mounting: self.encoder.mounting,
            encoder_rad_per_count: self.encoder.rad_per_count(n_gear),
            encoder_left_sign: sign(&self.encoder.left),
            encoder_right_sign: sign(&self.encoder.right),
            gyro_rad_s_per_lsb: 1.0 / self.gyro.lsb_per_rad_s,
            gyro_bits: self.gyro.bits,
            accel_m_s2_per_lsb: 1.0 / self.accel.lsb_per_m_s2,
            accel_bits: self.accel.bits,
            accel_mount_height_m: self.accel.mount_height_m,
        }
    }
}

/// What a DUT must know to turn raw readings into physical units. Bias and noise are deliberately
/// absent: a real controller does not know them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorScales {
    /// Quadrature counts per revolution of the encoder shaft.
    pub encoder_counts_per_rev: u32,
    pub encoder_mounting: EncoderMounting,
    /// Relative wheel angle `phi - theta` per count (rad), gear ratio included.
    pub encoder_rad_per_count: f64,
    /// +1, or -1 when the channel is inverted.
    pub encoder_left_sign: i8,
    pub encoder_right_sign: i8,
    pub gyro_rad_s_per_lsb: f64,
    pub gyro_bits: u8,
    pub accel_m_s2_per_lsb: f64,
    pub accel_bits: u8,
    pub accel_mount_height_m: f64,
}

/// One sample of every sensor, as the DSP's peripherals hold it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RawSensors {
    /// Encoder counters, wrapping modulo 2^32 (the unwrapped i64 count truncated to 32 bits, as a
    /// 32-bit eQEP position counter does). Unwrap by differences: [`unwrap_counts`].
    pub enc_left: i32,
    pub enc_right: i32,
    /// Pitch-rate word.
    pub gyro: i16,
    /// Accelerometer body-x and body-z words.
    pub acc_x: i16,
    pub acc_z: i16,
}

/// The plant constants the sensors need, passed explicitly so this module does not depend on the
/// parameter type (and a test can vary one without building a whole parameter set).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorContext {
    /// Gear ratio motor : wheel (`n`).
    pub n_gear: f64,
    /// Wheel radius (m).
    pub r_m: f64,
    /// Gravity (m/s^2).
    pub g_m_s2: f64,
    /// Rate at which `sample` is called (Hz); sets the per-sample noise sigma. Must be > 0.
    pub sample_rate_hz: f64,
}

/// The sensor set of one run: its configuration and one noise stream per noisy channel.
#[derive(Debug, Clone)]
pub struct Sensors {
    config: SensorConfig,
    gyro_rng: NoiseRng,
    accel_x_rng: NoiseRng,
    accel_z_rng: NoiseRng,
}

impl Sensors {
    /// Validates `config`; `seed` is the run seed (each channel uses its own stream of it, see
    /// [`crate::rng::stream`]).
    pub fn new(config: SensorConfig, seed: u64) -> Result<Self, SensorConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            gyro_rng: NoiseRng::new(seed, stream::GYRO),
            accel_x_rng: NoiseRng::new(seed, stream::ACCEL_X),
            accel_z_rng: NoiseRng::new(seed, stream::ACCEL_Z),
        })
    }

    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// Unwrapped `[left, right]` encoder counts for `k` (noise-free; the truth behind
    /// [`RawSensors::enc_left`]/`enc_right`).
    pub fn encoder_counts(&self, k: &Kinematics, n_gear: f64) -> [i64; 2] {
        let e = &self.config.encoder;
        [
            e.counts(Wheel::Left, k, n_gear),
            e.counts(Wheel::Right, k, n_gear),
        ]
    }

    /// Reads every sensor at the instant described by `k`. Each call draws exactly one gaussian
    /// per noisy channel (a channel whose noise density is not zero), so switching one channel's
    /// noise on or off never shifts another channel's series. A channel without noise draws
    /// nothing: its configuration cannot change during a run, its stream is never read, and
    /// zero noise adds an exact zero to a reading that is quantized anyway.
    pub fn sample(&mut self, k: &Kinematics, ctx: &SensorContext) -> RawSensors {
        self.sample_with(k, ctx, None)
    }

    /// [`sample`](Self::sample), reusing `trig` (the plant step's [`crate::StepOutput::trig`])
    /// when it was computed for `k.theta`. Same readings bit for bit.
    pub fn sample_with(
        &mut self,
        k: &Kinematics,
        ctx: &SensorContext,
        trig: Option<SinCos>,
    ) -> RawSensors {
        let [left, right] = self.encoder_counts(k, ctx.n_gear);

        let g = &self.config.gyro;
        let mut rate = k.theta_dot + g.bias_rad_s;
        if g.noise_density_rad_s_per_rthz != 0.0 {
            let sigma_g = white_noise_sigma(g.noise_density_rad_s_per_rthz, ctx.sample_rate_hz);
            rate += sigma_g * self.gyro_rng.gaussian();
        }

        let a = &self.config.accel;
        let sc = match trig {
            Some(t) => t.for_angle(k.theta),
            None => SinCos::of(k.theta),
        };
        let [fx, fz] = specific_force_body_sc(k, ctx.r_m, ctx.g_m_s2, a.mount_height_m, &sc);
        let mut fx = fx + a.bias_x_m_s2;
        let mut fz = fz + a.bias_z_m_s2;
        if a.noise_density_m_s2_per_rthz != 0.0 {
            let sigma_a = white_noise_sigma(a.noise_density_m_s2_per_rthz, ctx.sample_rate_hz);
            fx += sigma_a * self.accel_x_rng.gaussian();
            fz += sigma_a * self.accel_z_rng.gaussian();
        }

        RawSensors {
            // Truncation to 32 bits is the documented wrap of the position counter.
            enc_left: left as i32,
            enc_right: right as i32,
            gyro: g.quantize(rate),
            acc_x: a.quantize(fx),
            acc_z: a.quantize(fz),
        }
    }
}
