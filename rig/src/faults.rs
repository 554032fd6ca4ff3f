//! Fault injection, each fault active over a time window of the run `[from_s, to_s)`:
//! sensor faults on the raw counts the DUT receives, actuator faults on the voltage the plant
//! gets, and link faults on the bytes and frames the rig sends and receives. The rig can only
//! corrupt or drop what passes through it: a link fault never reaches inside the DUT, and on
//! the `in-process` link (no bytes) it is refused at validation rather than silently ignored.

use super::link::LinkKind;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::rng::NoiseRng;
use wiprig_protocol::{ActuatorFrame, SensorFrame};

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
    /// The quadrature decoder misses this fraction of the counts of one encoder (noise on the
    /// A/B lines, a too-slow counter). Missed counts are gone for good: the offset they leave
    /// stays after the window.
    EncoderCountLoss {
        channel: SensorChannel,
        fraction: f64,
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
        /// The rig applies each reply this many periods after it arrived (transport latency).
        #[serde(default)]
        delay_periods: u32,
        /// Plus a random 0..=jitter_periods more, per reply.
        #[serde(default)]
        jitter_periods: u32,
    },
    /// The DUT loses power: no frame goes either way and the motor bridge gets no command
    /// (it is off: no torque, no braking). Afterwards traffic resumes; what the DUT does then
    /// (resume, or stay in its safe state) is what the run measures.
    PowerLoss,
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
            Fault::PowerLoss => {}
            Fault::EncoderCountLoss { channel, fraction } => {
                if !matches!(
                    channel,
                    SensorChannel::EncoderLeft | SensorChannel::EncoderRight
                ) {
                    return Err(format!(
                        "encoder_count_loss needs an encoder channel, got {channel:?}"
                    ));
                }
                probability("fraction", fraction)?;
            }
            Fault::Link {
                corrupt_byte_probability,
                drop_frame_probability,
                delay_periods,
                jitter_periods,
            } => {
                probability("corrupt_byte_probability", corrupt_byte_probability)?;
                probability("drop_frame_probability", drop_frame_probability)?;
                if delay_periods as usize + jitter_periods as usize > MAX_DELAY_PERIODS {
                    return Err(format!(
                        "delay_periods + jitter_periods must be <= {MAX_DELAY_PERIODS}"
                    ));
                }
                if corrupt_byte_probability > 0.0 && *link == LinkKind::InProcess {
                    return Err("byte corruption needs a link that carries bytes (wire, pty, serial); in-process passes frames as values".into());
                }
            }
        }
        Ok(())
    }
}

/// Most faults one scenario may inject. The injector walks every fault several times per
/// period (sensors, actuator, link, power, delay) whether it is active or not, so the count is
/// a per-sample cost: 64 is far beyond a fault campaign's handful and keeps it small.
pub const MAX_FAULTS: usize = 64;

/// Longest reply delay the delay line holds (periods).
pub const MAX_DELAY_PERIODS: usize = 1000;

/// Applies the active faults of a run; owns the faults' own random stream so that adding a
/// fault never changes the sensor noise.
pub struct FaultInjector {
    faults: Vec<FaultSpec>,
    rng: NoiseRng,
    /// The value each stuck sensor fault froze at (by fault index).
    stuck: Vec<Option<f64>>,
    /// Per encoder-count-loss fault: the last true count seen and the counts lost so far.
    lost_counts: Vec<(Option<f64>, f64)>,
    /// Replies waiting to be applied: (due sample index, reply).
    delayed: std::collections::VecDeque<(u64, ActuatorFrame)>,
    /// The reply currently applied by the delay line.
    current: Option<ActuatorFrame>,
    sample: u64,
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
            lost_counts: vec![(None, 0.0); faults.len()],
            delayed: std::collections::VecDeque::new(),
            current: None,
            sample: 0,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Sensor faults on the frame about to be sent at run time `t`.
    pub fn sensors(&mut self, t: f64, frame: &mut SensorFrame) {
        for (i, spec) in self.faults.iter().enumerate() {
            if let Fault::EncoderCountLoss { channel, fraction } = spec.fault {
                let clean = channel_value(frame, channel);
                let (last, lost) = &mut self.lost_counts[i];
                if let Some(prev) = *last
                    && spec.active(t)
                {
                    *lost += fraction * (clean - prev);
                }
                *last = Some(clean);
                set_channel(frame, channel, clean - lost.trunc());
                continue;
            }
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
                    ..
                } => (
                    c.max(corrupt_byte_probability),
                    d.max(drop_frame_probability),
                ),
                _ => (c, d),
            })
    }

    /// Whether the DUT is without power at `t`.
    pub fn power_lost(&self, t: f64) -> bool {
        self.faults
            .iter()
            .any(|s| s.active(t) && matches!(s.fault, Fault::PowerLoss))
    }

    /// The reply to apply for the sample at `t`, given the newest one received: passes it
    /// through, or, under a delay fault, the one that is due now (the previous one held until
    /// then). Called once per applied sample.
    pub fn delay(&mut self, t: f64, newest: ActuatorFrame) -> ActuatorFrame {
        let (delay, jitter) =
            self.faults
                .iter()
                .filter(|s| s.active(t))
                .fold((0, 0), |(d, j), s| match s.fault {
                    Fault::Link {
                        delay_periods,
                        jitter_periods,
                        ..
                    } => (d.max(delay_periods), j.max(jitter_periods)),
                    _ => (d, j),
                });
        let k = self.sample;
        self.sample += 1;
        if delay == 0 && jitter == 0 && self.delayed.is_empty() {
            self.current = Some(newest);
            return newest;
        }
        let extra = if jitter > 0 {
            ((self.rng.uniform() * f64::from(jitter + 1)) as u64).min(u64::from(jitter))
        } else {
            0
        };
        // Keep arrival order: a reply never overtakes an older one on a serial line.
        let due = k + u64::from(delay) + extra;
        let due = self.delayed.back().map_or(due, |&(d, _)| due.max(d));
        if self.delayed.len() <= MAX_DELAY_PERIODS {
            self.delayed.push_back((due, newest));
        }
        while let Some(&(d, f)) = self.delayed.front() {
            if d > k {
                break;
            }
            self.current = Some(f);
            self.delayed.pop_front();
        }
        self.current.unwrap_or_default()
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
