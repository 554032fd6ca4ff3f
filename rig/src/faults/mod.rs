//! Fault injection, each fault active over a time window of the run `[from_s, to_s)`:
//! sensor faults on the raw counts the DUT receives, actuator faults on the voltage the plant
//! gets, and link faults on the bytes and frames the rig sends and receives. The rig can only
//! corrupt or drop what passes through it: a link fault never reaches inside the DUT, and on
//! the `in-process` link (no bytes) it is refused at validation rather than silently ignored.
//!
//! Each kind of fault is a [`FaultHook`] in a file of its own (its validation, its effect, its
//! state); the [`FaultInjector`] only walks the windows and combines what the hooks say. A new
//! kind is one file and one arm of `Fault::hook`, not an edit of every injector method.

mod actuator;
mod channel;
mod check;
mod delay_line;
mod encoder_count_loss;
mod link;
mod power_loss;
mod sensor;
#[cfg(test)]
mod tests;

pub use channel::SensorChannel;
pub use link::LinkEffect;

use crate::link::{LinkCapabilities, LinkKind};
use delay_line::DelayLine;
use serde::{Deserialize, Serialize};
use wiprig_plant_emulator::rng::{NoiseRng, stream};
use wiprig_protocol::{ActuatorFrame, SensorFrame};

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

impl Fault {
    /// A fresh hook applying this fault. Fresh per run: hooks carry state (a stuck value, the
    /// counts lost so far) that must not leak from one run into the next.
    fn hook(&self) -> Box<dyn FaultHook + Send> {
        match *self {
            Fault::Sensor {
                channel,
                bias_lsb,
                drift_lsb_per_s,
                noise_lsb,
                stuck,
                dropout,
            } => Box::new(sensor::SensorFault::new(
                channel,
                bias_lsb,
                drift_lsb_per_s,
                noise_lsb,
                stuck,
                dropout,
            )),
            Fault::EncoderCountLoss { channel, fraction } => {
                Box::new(encoder_count_loss::EncoderCountLoss::new(channel, fraction))
            }
            Fault::Actuator {
                gain,
                offset_v,
                dead_band_v,
                saturation_v,
            } => Box::new(actuator::ActuatorFault {
                gain,
                offset_v,
                dead_band_v,
                saturation_v,
            }),
            Fault::Link {
                corrupt_byte_probability,
                drop_frame_probability,
                delay_periods,
                jitter_periods,
            } => Box::new(link::LinkFault(LinkEffect {
                corrupt_byte_probability,
                drop_frame_probability,
                delay_periods,
                jitter_periods,
            })),
            Fault::PowerLoss => Box::new(power_loss::PowerLoss),
        }
    }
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

    /// Refuses values that make no sense and faults the link cannot apply: the window here
    /// (common to every kind), the rest by the kind's own hook.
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
        self.fault.hook().validate(link.capabilities())
    }
}

/// Most faults one scenario may inject. The injector walks every fault several times per
/// period (sensors, actuator, link, power, delay) whether it is active or not, so the count is
/// a per-sample cost: 64 is far beyond a fault campaign's handful and keeps it small.
pub const MAX_FAULTS: usize = 64;

/// Longest reply delay the delay line holds (periods).
pub const MAX_DELAY_PERIODS: usize = 1000;

/// One kind of fault, as the injector sees it. Every method has a neutral default, so a kind
/// implements only what it touches (as rapier's `PhysicsHooks` do): a power loss says nothing
/// about sensors, a sensor fault nothing about the link.
///
/// Only [`FaultHook::on_sensors`] is called outside the fault's window (with `active` false),
/// because some kinds keep state across it; the other effects are asked for only while the
/// fault is active.
pub trait FaultHook {
    /// Refuses parameters that make no sense, or that `link` cannot apply. The message goes
    /// back to whoever wrote the spec.
    fn validate(&self, _link: &LinkCapabilities) -> Result<(), String> {
        Ok(())
    }

    /// Alters the sensor frame about to be sent at run time `t`; the fault's window starts at
    /// `from_s`. Called every sample, in spec order, active or not. `rng` is the stream shared
    /// by every fault: a hook draws from it only when it must, or it shifts every later draw.
    fn on_sensors(
        &mut self,
        _active: bool,
        _t: f64,
        _from_s: f64,
        _frame: &mut SensorFrame,
        _rng: &mut NoiseRng,
    ) {
    }

    /// The voltage the plant gets for commanded `v`. Active faults chain in spec order.
    fn on_voltage(&self, v: f64) -> f64 {
        v
    }

    /// What this fault does to the link.
    fn link_effect(&self) -> LinkEffect {
        LinkEffect::NONE
    }

    /// Whether this fault leaves the DUT without power.
    fn cuts_power(&self) -> bool {
        false
    }
}

/// Applies the active faults of a run; owns the faults' own random stream so that adding a
/// fault never changes the sensor noise.
pub struct FaultInjector {
    /// One hook per fault, in spec order (the order effects compose and random draws happen),
    /// with the spec that gives its window.
    hooks: Vec<(FaultSpec, Box<dyn FaultHook + Send>)>,
    /// The one stream every fault draws from, in a fixed order (see the methods).
    rng: NoiseRng,
    delay_line: DelayLine,
}

impl FaultInjector {
    pub fn new(faults: &[FaultSpec], seed: u64) -> Self {
        Self {
            hooks: faults.iter().map(|f| (*f, f.fault.hook())).collect(),
            rng: NoiseRng::new(seed, stream::SCRIPTS + 1),
            delay_line: DelayLine::default(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.hooks.is_empty()
    }

    fn active(&self, t: f64) -> impl Iterator<Item = &dyn FaultHook> {
        self.hooks
            .iter()
            .filter(move |(spec, _)| spec.active(t))
            .map(|(_, hook)| &**hook as &dyn FaultHook)
    }

    /// The link faults active at `t`, combined.
    fn link_effect(&self, t: f64) -> LinkEffect {
        self.active(t)
            .fold(LinkEffect::NONE, |e, hook| e.max(hook.link_effect()))
    }

    /// Sensor faults on the frame about to be sent at run time `t`.
    pub fn sensors(&mut self, t: f64, frame: &mut SensorFrame) {
        for (spec, hook) in &mut self.hooks {
            hook.on_sensors(spec.active(t), t, spec.from_s, frame, &mut self.rng);
        }
    }

    /// Actuator faults on the commanded voltage at run time `t`.
    pub fn actuator(&self, t: f64, volts: f64) -> f64 {
        self.active(t).fold(volts, |v, hook| hook.on_voltage(v))
    }

    /// Link faults active at `t`: (byte corruption probability, frame drop probability).
    pub fn link(&self, t: f64) -> (f64, f64) {
        let e = self.link_effect(t);
        (e.corrupt_byte_probability, e.drop_frame_probability)
    }

    /// Whether the DUT is without power at `t`.
    pub fn power_lost(&self, t: f64) -> bool {
        self.active(t).any(|hook| hook.cuts_power())
    }

    /// The reply to apply for the sample at `t`, given the newest one received: passes it
    /// through, or, under a delay fault, the one that is due now (the previous one held until
    /// then). Called once per applied sample.
    pub fn delay(&mut self, t: f64, newest: ActuatorFrame) -> ActuatorFrame {
        let e = self.link_effect(t);
        self.delay_line
            .apply(e.delay_periods, e.jitter_periods, newest, &mut self.rng)
    }

    /// Whether to drop the sensor frame at `t`.
    pub fn drop_frame(&mut self, t: f64) -> bool {
        let (_, p) = self.link(t);
        p > 0.0 && self.rng.uniform() < p
    }
}
