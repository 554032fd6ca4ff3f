//! Fault injection, each fault active over a time window of the run `[from_s, to_s)`:
//! sensor faults on the raw counts the DUT receives, actuator faults on the voltage the plant
//! gets, and link faults on the bytes and frames the rig sends and receives. The rig can only
//! corrupt or drop what passes through it: a link fault never reaches inside the DUT, and on
//! the `in-process` link (no bytes) it is refused at validation rather than silently ignored.

use super::link::LinkKind;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::rng::NoiseRng;
use wiprig_protocol::SensorFrame;

/// A raw sensor channel of the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorChannel {
    Gyro,
    AccelX,
    AccelZ,
    EncoderLeft,
    EncoderRight,
}

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// A sensor reads wrong, in its raw LSB (counts for encoders).
    Sensor {
        channel: SensorChannel,
        /// Constant offset added.
        #[serde(default)]
        bias_lsb: f64,
        /// Offset growing from 0 at `from_s`.
        #[serde(default)]
        drift_lsb_per_s: f64,
        /// Extra white noise (standard deviation).
        #[serde(default)]
        noise_lsb: f64,
        /// Holds the value it had when the fault began.
        #[serde(default)]
        stuck: bool,
        /// Reads 0 (a disconnected sensor or a lost encoder signal).
        #[serde(default)]
        dropout: bool,
    },
    /// The power stage does not apply what was commanded: v = gain * (dead-banded command) +
    /// offset, then clipped at +-saturation_v.
    Actuator {
        #[serde(default = "one")]
        gain: f64,
        #[serde(default)]
        offset_v: f64,
        /// Commands with |v| below this give 0 V.
        #[serde(default)]
        dead_band_v: f64,
        saturation_v: Option<f64>,
    },
    /// The link loses or damages what the rig sends and receives.
    Link {
        /// Each octet (both directions) gets one random bit flipped with this probability.
        #[serde(default)]
        corrupt_byte_probability: f64,
        /// Each sensor frame the rig would send is dropped with this probability.
        #[serde(default)]
        drop_frame_probability: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// One fault and its window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    pub from_s: f64,
    pub to_s: f64,
    pub fault: Fault,
}

impl FaultSpec {
    pub fn active(&self, t: f64) -> bool {
        t >= self.from_s && t < self.to_s
    }

    /// Refuses values that make no sense and faults the link cannot apply.
    pub fn validate(&self, link: &LinkKind) -> Result<(), String> {
        if !(self.from_s.is_finite()
            && self.to_s.is_finite()
            && self.from_s >= 0.0
            && self.to_s > self.from_s)
        {
            return Err(format!(
                "window must have 0 <= from_s < to_s, got [{}, {})",
                self.from_s, self.to_s
            ));
        }
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be finite, got {v}"))
            }
        };
        let probability = |name: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(format!("{name} must be in [0, 1], got {p}"))
            }
        };
        match self.fault {
            Fault::Sensor {
                bias_lsb,
                drift_lsb_per_s,
                noise_lsb,
                stuck,
                dropout,
                ..
            } => {
                finite("bias_lsb", bias_lsb)?;
                finite("drift_lsb_per_s", drift_lsb_per_s)?;
                if !(noise_lsb.is_finite() && noise_lsb >= 0.0) {
                    return Err(format!("noise_lsb must be >= 0, got {noise_lsb}"));
                }
                if stuck && dropout {
                    return Err("stuck and dropout cannot both be set".into());
                }
                let nothing = bias_lsb == 0.0
                    && drift_lsb_per_s == 0.0
                    && noise_lsb == 0.0
                    && !stuck
                    && !dropout;
                if nothing {
                    return Err("a sensor fault must set bias_lsb, drift_lsb_per_s, noise_lsb, stuck or dropout".into());
                }
            }
            Fault::Actuator {
                gain,
                offset_v,
                dead_band_v,
                saturation_v,
            } => {
                finite("gain", gain)?;
                finite("offset_v", offset_v)?;
                if !(dead_band_v.is_finite() && dead_band_v >= 0.0) {
                    return Err(format!("dead_band_v must be >= 0, got {dead_band_v}"));
                }
                if let Some(s) = saturation_v
                    && !(s.is_finite() && s > 0.0)
                {
                    return Err(format!("saturation_v must be > 0, got {s}"));
                }
            }
            Fault::Link {
                corrupt_byte_probability,
                drop_frame_probability,
            } => {
                probability("corrupt_byte_probability", corrupt_byte_probability)?;
                probability("drop_frame_probability", drop_frame_probability)?;
                if corrupt_byte_probability > 0.0 && *link == LinkKind::InProcess {
                    return Err("byte corruption needs a link that carries bytes (wire, pty, serial); in-process passes frames as values".into());
                }
            }
        }
        Ok(())
    }
}

/// Applies the active faults of a run; owns the faults' own random stream so that adding a
/// fault never changes the sensor noise.
pub struct FaultInjector {
    faults: Vec<FaultSpec>,
    rng: NoiseRng,
    /// The value each stuck sensor fault froze at (by fault index).
    stuck: Vec<Option<f64>>,
}

fn channel_value(f: &SensorFrame, c: SensorChannel) -> f64 {
    match c {
        SensorChannel::Gyro => f64::from(f.gyro),
        SensorChannel::AccelX => f64::from(f.accel_x),
        SensorChannel::AccelZ => f64::from(f.accel_z),
        SensorChannel::EncoderLeft => f64::from(f.encoder_left),
        SensorChannel::EncoderRight => f64::from(f.encoder_right),
    }
}

fn set_channel(f: &mut SensorFrame, c: SensorChannel, v: f64) {
    // Saturate like the sensor's own register would; encoders wrap as counters do.
    let i16_of = |v: f64| v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
    let i32_wrapping = |v: f64| (v.round() as i64) as i32;
    match c {
        SensorChannel::Gyro => f.gyro = i16_of(v),
        SensorChannel::AccelX => f.accel_x = i16_of(v),
        SensorChannel::AccelZ => f.accel_z = i16_of(v),
        SensorChannel::EncoderLeft => f.encoder_left = i32_wrapping(v),
        SensorChannel::EncoderRight => f.encoder_right = i32_wrapping(v),
    }
}

impl FaultInjector {
    pub fn new(faults: &[FaultSpec], seed: u64) -> Self {
        Self {
            faults: faults.to_vec(),
            rng: NoiseRng::new(seed, wiprig_plant_emulator::rng::stream::SCRIPTS + 1),
            stuck: vec![None; faults.len()],
        }
    }

    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Sensor faults on the frame about to be sent at run time `t`.
    pub fn sensors(&mut self, t: f64, frame: &mut SensorFrame) {
        for (i, spec) in self.faults.iter().enumerate() {
            let Fault::Sensor {
                channel,
                bias_lsb,
                drift_lsb_per_s,
                noise_lsb,
                stuck,
                dropout,
            } = spec.fault
            else {
                continue;
            };
            if !spec.active(t) {
                self.stuck[i] = None;
                continue;
            }
            let clean = channel_value(frame, channel);
            let value = if dropout {
                0.0
            } else if stuck {
                *self.stuck[i].get_or_insert(clean)
            } else {
                let noise = if noise_lsb > 0.0 {
                    noise_lsb * self.rng.gaussian()
                } else {
                    0.0
                };
                clean + bias_lsb + drift_lsb_per_s * (t - spec.from_s) + noise
            };
            set_channel(frame, channel, value);
        }
    }

    /// Actuator faults on the commanded voltage at run time `t`.
    pub fn actuator(&self, t: f64, volts: f64) -> f64 {
        let mut v = volts;
        for spec in self.faults.iter().filter(|s| s.active(t)) {
            if let Fault::Actuator {
                gain,
                offset_v,
                dead_band_v,
                saturation_v,
            } = spec.fault
            {
                let banded = if v.abs() < dead_band_v { 0.0 } else { v };
                v = gain * banded + offset_v;
                if let Some(s) = saturation_v {
                    v = v.clamp(-s, s);
                }
            }
        }
        v
    }

    /// Link faults active at `t`: (byte corruption probability, frame drop probability).
    pub fn link(&self, t: f64) -> (f64, f64) {
        self.faults
            .iter()
            .filter(|s| s.active(t))
            .fold((0.0, 0.0), |(c, d), s| match s.fault {
                Fault::Link {
                    corrupt_byte_probability,
                    drop_frame_probability,
                } => (
                    c.max(corrupt_byte_probability),
                    d.max(drop_frame_probability),
                ),
                _ => (c, d),
            })
    }

    /// Whether to drop the sensor frame at `t`.
    pub fn drop_frame(&mut self, t: f64) -> bool {
        let (_, p) = self.link(t);
        p > 0.0 && self.rng.uniform() < p
    }
}

/// Flips one random bit in each octet with probability `p` (what a noisy UART does).
pub fn corrupt(bytes: &mut [u8], p: f64, rng: &mut NoiseRng) -> u64 {
    let mut flipped = 0;
    if p <= 0.0 {
        return 0;
    }
    for b in bytes {
        if rng.uniform() < p {
            *b ^= 1 << ((rng.uniform() * 8.0) as u32).min(7);
            flipped += 1;
        }
    }
    flipped
}
