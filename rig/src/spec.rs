//! The campaign spec (JSON): what to emulate, how to reach the DUT, what to push it with and
//! what counts as passing. Unknown fields are rejected and every bad value is named by its path
//! (`scenarios[1].duration_s`), because a typo in a test spec must not silently test something
//! else.

use super::budget::OnBudget;
use super::criteria::Criterion;
use super::faults::{FaultSpec, MAX_FAULTS};
use super::link::{FirmwareChoice, LinkKind};
use super::sweep::SweepSpec;
use serde::{Deserialize, Serialize};
use wiprig_firmware::controller::ObserverChoice;
use wiprig_plant_emulator::disturbance::MAX_DESCRIPTION_BYTES;
use wiprig_plant_emulator::{Params, PlantConfig, ScriptSpec, SensorConfig};
use wiprig_protocol::{Configure, DeadZone, ObserverKind};

pub use super::error::SpecError;

fn bad(field: impl Into<String>, reason: impl Into<String>) -> SpecError {
    SpecError::new(field, reason)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    /// The rig waits for the reply to frame k before stepping: deterministic, as fast as possible.
    #[default]
    Lockstep,
    /// Fixed-rate loop on a dedicated thread; the DUT free-runs.
    Realtime,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingSpec {
    pub mode: TimingMode,
    pub rate_hz: u32,
    /// Lockstep: how long to wait for the reply to a frame before counting it lost.
    pub reply_timeout_ms: u32,
    /// Real time: keep idle CPUs polling instead of halting while the run lasts (a PM QoS
    /// wake-up latency request of 0, as `cyclictest` makes; costs power, cuts the wake-up
    /// latency of the loop and of the PTY path). Recorded in the run's real-time setup.
    pub idle_poll: bool,
    /// Real time: the longest single lateness (a stall) the rig's loop may have, in ms. Unset:
    /// derived from the plant (see `rig::budget`; 20.4 ms for the reference set).
    pub max_stall_ms: Option<f64>,
    /// Real time: the share of periods that may overrun or be skipped by stalls (0..=1).
    /// Unset: 0.01.
    pub max_overrun_rate: Option<f64>,
    /// Real time: what a broken budget does to the run: `invalidate` (the default: run on, the
    /// verdict is `invalid`), `abort` (stop at once, keeping the data; `invalid`) or
    /// `continue` (judge the DUT anyway; the breach is still recorded).
    pub on_budget: OnBudget,
}

impl Default for TimingSpec {
    fn default() -> Self {
        Self {
            mode: TimingMode::Lockstep,
            rate_hz: 1000,
            reply_timeout_ms: 1000,
            idle_poll: true,
            max_stall_ms: None,
            max_overrun_rate: None,
            on_budget: OnBudget::Invalidate,
        }
    }
}

/// Controller settings sent with `Configure`; absent fields keep the firmware's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerSpec {
    pub hfmc: Option<bool>,
    /// HFMC gain H (rad per N s, negative).
    pub h: Option<f64>,
    /// HFMC dead zone [lower, upper] (N).
    pub dead_zone_n: Option<[f64; 2]>,
    pub observer: Option<ObserverChoice>,
    /// Observer pole magnitude (1/s).
    pub observer_pole: Option<f64>,
}

impl ControllerSpec {
    /// `other`'s fields where set, else ours.
    pub fn merged(&self, other: &ControllerSpec) -> ControllerSpec {
        ControllerSpec {
            hfmc: other.hfmc.or(self.hfmc),
            h: other.h.or(self.h),
            dead_zone_n: other.dead_zone_n.or(self.dead_zone_n),
            observer: other.observer.or(self.observer),
            observer_pole: other.observer_pole.or(self.observer_pole),
        }
    }

    fn validate(&self, path: &str) -> Result<(), SpecError> {
        if let Some(h) = self.h
            && !(h.is_finite() && (-10.0..=0.0).contains(&h))
        {
            return Err(bad(
                format!("{path}.h"),
                format!("must be in [-10, 0] rad/(N s) (negative: F_d points toward -x), got {h}"),
            ));
        }
        if let Some([lo, hi]) = self.dead_zone_n
            && !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi >= lo && hi < 4.0e6)
        {
            return Err(bad(
                format!("{path}.dead_zone_n"),
                format!("must be [lower, upper] with 0 <= lower <= upper, got [{lo}, {hi}]"),
            ));
        }
        if let Some(p) = self.observer_pole
            && !(p.is_finite() && p > 0.0 && p <= 2000.0)
        {
            return Err(bad(
                format!("{path}.observer_pole"),
                format!("must be in (0, 2000] 1/s, got {p}"),
            ));
        }
        Ok(())
    }

    /// The protocol message (integers in wire units).
    pub fn to_configure(&self) -> Configure {
        Configure {
            hfmc_enabled: self.hfmc,
            observer: self.observer.map(|c| match c {
                ObserverChoice::Moment => ObserverKind::Moment,
                ObserverChoice::MinNorm => ObserverKind::MinNorm,
                ObserverChoice::WheelRow => ObserverKind::WheelRow,
            }),
            h_gain_urad_per_ns: self.h.map(|h| (h * 1e6).round() as i32),
            dead_zone: self.dead_zone_n.map(|[lo, hi]| DeadZone {
                lower_mn: (lo * 1e3).round() as u32,
                upper_mn: (hi * 1e3).round() as u32,
            }),
            observer_pole_mrad_s: self.observer_pole.map(|p| -(p * 1e3).round() as i32),
        }
    }
}

/// The emulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSpec {
    /// A parameter set in the parameter-file format (`{"base": "reference", "M": 27}`).
    pub params: serde_json::Value,
    pub substeps: u32,
    pub fall_angle_deg: f64,
    pub armature_inductance_h: Option<f64>,
    pub sensors: SensorConfig,
}

impl Default for PlantSpec {
    fn default() -> Self {
        Self {
            params: serde_json::json!({"base": "reference"}),
            substeps: 1,
            fall_angle_deg: PlantConfig::DEFAULT_FALL_ANGLE_RAD.to_degrees(),
            armature_inductance_h: None,
            sensors: SensorConfig::default(),
        }
    }
}

impl PlantSpec {
    pub fn params(&self) -> Result<Params, SpecError> {
        Params::from_json(&self.params.to_string()).map_err(|e| bad("plant.params", e.to_string()))
    }

    pub fn config(&self) -> Result<PlantConfig, SpecError> {
        let mut c = PlantConfig::new(self.params()?);
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(bad(
                "plant.substeps",
                format!("must be in 1..=1000, got {}", self.substeps),
            ));
        }
        c.substeps = self.substeps;
        if !(self.fall_angle_deg > 0.0 && self.fall_angle_deg <= 90.0) {
            return Err(bad(
                "plant.fall_angle_deg",
                format!("must be in (0, 90], got {}", self.fall_angle_deg),
            ));
        }
        c.fall_angle_rad = self.fall_angle_deg.to_radians();
        if let Some(l) = self.armature_inductance_h
            && !(l.is_finite() && l > 0.0)
        {
            return Err(bad(
                "plant.armature_inductance_h",
                format!("must be > 0 H, got {l}"),
            ));
        }
        c.armature_inductance_h = self.armature_inductance_h;
        self.sensors
            .validate()
            .map_err(|e| bad("plant", e.to_string()))?;
        Ok(c)
    }
}

/// One scenario: a run of `duration_s` with a disturbance script and pass criteria.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    pub duration_s: f64,
    /// Initial [phi, phi_dot, theta, theta_dot] (rad, rad/s).
    #[serde(default)]
    pub x0: [f64; 4],
    #[serde(default, deserialize_with = "script_with_located_errors")]
    pub disturbance: ScriptSpec,
    /// Overrides of the campaign's controller settings.
    #[serde(default)]
    pub controller: ControllerSpec,
    #[serde(default = "default_tilt_limit")]
    pub tilt_limit_deg: f64,
    #[serde(default)]
    pub criteria: Vec<Criterion>,
    /// Faults injected over time windows of the run.
    #[serde(default)]
    pub faults: Vec<FaultSpec>,
    /// Multiplies every disturbance force (a sweep's `push_scale`).
    #[serde(default = "one")]
    pub push_scale: f64,
    /// Which firmware build this scenario tests (overrides the campaign's): one of
    /// [`FIRMWARES`]; a campaign naming several compares them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub firmware: Option<String>,
    /// Tags a rig must have to run this scenario, on top of the campaign's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub requires: Vec<String>,
    /// An emulated UART for this scenario (overrides the campaign's; see [`crate::line`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<crate::line::LineSpec>,
}

/// Firmware builds the rig can launch: `rust` (the `wiprig-firmware` binary, or the same code
/// in-process on the simulated links), `c` (the fixed-point C build, `firmware/c/`, a
/// process on the `pty` link exactly as the TMS320 sits on a UART) and `mcu` (the Rust
/// build's no_std core as a bare-metal Cortex-M3 image, `firmware/mcu/`, under QEMU with its
/// UART on the `pty` link).
pub const FIRMWARES: [&str; 3] = ["rust", "c", "mcu"];

/// The one build a simulated link (in-process, wire) runs inside the rig; every other build of
/// [`FIRMWARES`] runs as a process, on the pty link.
pub const BUILT_IN_FIRMWARE: &str = "rust";

fn one() -> f64 {
    1.0
}

/// Parses a disturbance script with the plant crate's own parser, which names the segment and
/// field of a mistake (serde loses the path inside the internally tagged segment enum).
fn script_with_located_errors<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<ScriptSpec, D::Error> {
    let value = serde_json::Value::deserialize(d)?;
    ScriptSpec::from_json(&value.to_string()).map_err(serde::de::Error::custom)
}

fn default_tilt_limit() -> f64 {
    20.0
}

/// A whole campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSpec {
    pub name: String,
    #[serde(default)]
    pub description: Option<String>,
    /// Seed of every random source (sensor noise); the same seed gives the same series.
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub plant: PlantSpec,
    #[serde(default = "default_link")]
    pub link: LinkKind,
    #[serde(default)]
    pub timing: TimingSpec,
    #[serde(default)]
    pub controller: ControllerSpec,
    /// The firmware every scenario tests unless it names its own (default `rust`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub firmware: Option<String>,
    pub scenarios: Vec<ScenarioSpec>,
    /// Repeat the scenarios over a parameter grid and/or Monte Carlo draws.
    #[serde(default)]
    pub sweep: SweepSpec,
    /// Tags a rig must have to run this campaign's runs (see [`requires`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub requires: Vec<String>,
    /// A worst-case search over one scenario (`wiprig search`; see [`crate::search`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub search: Option<crate::search::SearchSpec>,
    /// An emulated UART between the rig and the DUT, for every scenario that sets none: its
    /// serialization time and the DUT's compute delay the commands (see [`crate::line`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<crate::line::LineSpec>,
    /// `wiprig gate`'s limits where the metrics table's tolerances are not this campaign's:
    /// `{"max_tilt_deg": {"p95_worse_by_at_most": 0.5}}` (see [`crate::gate`]).
    #[serde(default, skip_serializing_if = "crate::gate::GateSpec::is_empty")]
    pub gate: crate::gate::GateSpec,
}

fn default_link() -> LinkKind {
    LinkKind::Wire
}

/// Longest scenario accepted (s): an hour at 1 kHz is 3.6 M samples per channel.
pub const MAX_DURATION_S: f64 = 3600.0;

/// Longest campaign or scenario name (bytes, UTF-8). A name is copied into every run's label,
/// record and spec, so a sweep multiplies it; 200 bytes is a descriptive name with room.
pub const MAX_NAME_BYTES: usize = 200;

/// Most staircase step statistics one run keeps: the steps that start within the run, once
/// for the whole run and once more per distinct criterion window (each window has its own
/// accumulator). Every sample is checked against each of them, and the whole run's are stored
/// with its metrics, so they are bounded here rather than by a staircase's `count` (which may
/// say 4294967295): the paper's staircase has 6 steps, and a step every 4 s for an hour is 900.
pub const MAX_STEP_STATS: u64 = 1024;

/// `value` fits in `max` bytes, or an error naming `field`.
fn check_len(field: impl Into<String>, value: &str, max: usize) -> Result<(), SpecError> {
    if value.len() <= max {
        return Ok(());
    }
    Err(bad(
        field,
        format!("{} bytes, longer than the {max} allowed", value.len()),
    ))
}

/// The field path of a disturbance error, as precise as the error is
/// (`scenarios[0].disturbance.segments[2].count`).
fn disturbance_field(path: &str, e: &wiprig_plant_emulator::DisturbanceError) -> String {
    let mut field = format!("{path}.disturbance");
    if let Some(i) = e.segment {
        field.push_str(&format!(".segments[{i}]"));
    }
    if let Some(f) = &e.field {
        field.push('.');
        field.push_str(f);
    }
    field
}

/// Refuses a scenario whose staircases would make the run keep more than [`MAX_STEP_STATS`]
/// step statistics. Counted from the script without building a step.
fn check_step_stats(
    path: &str,
    scenario: &ScenarioSpec,
    script: &wiprig_plant_emulator::DisturbanceScript,
) -> Result<(), SpecError> {
    let mut steps = 0u64;
    for (segment, n) in script.staircase_step_counts(scenario.duration_s) {
        steps += u64::from(n);
        if steps > MAX_STEP_STATS {
            return Err(bad(
                format!("{path}.disturbance.segments[{segment}].count"),
                format!(
                    "the staircases have {steps} or more steps within the run's {} s, more than the {MAX_STEP_STATS} a run measures: lower `count` or lengthen `interval_s`",
                    scenario.duration_s
                ),
            ));
        }
    }
    let windows = super::criteria::windows(&scenario.criteria).len() as u64;
    let kept = steps.saturating_mul(1 + windows);
    if kept > MAX_STEP_STATS {
        return Err(bad(
            format!("{path}.criteria"),
            format!(
                "{windows} distinct criterion windows each measure the run's {steps} staircase steps again: {kept} step statistics, more than the {MAX_STEP_STATS} a run keeps"
            ),
        ));
    }
    Ok(())
}

impl CampaignSpec {
    /// Parses and validates a campaign file (a tool's shortcut: what runs goes through
    /// `plan::Plan::build`, which validates [`parse`](Self::parse)'s result once).
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let spec = Self::parse(text)?;
        spec.validate()?;
        Ok(spec)
    }

    /// Parses a campaign file without validating its values: every shape error names its
    /// field.
    pub fn parse(text: &str) -> Result<Self, SpecError> {
        // serde alone reports a line and column; the path (`scenarios[0].duration_s`) is what
        // a person fixing the file needs.
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: CampaignSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            // A syntax error has no field of its own: the path ends in `?` (the key serde was
            // about to read). Name the object it is in, and say it is the JSON that is wrong.
            let syntax = inner.is_syntax() || inner.is_eof();
            let path = if syntax {
                path.trim_end_matches('?').trim_end_matches('.').to_string()
            } else {
                path
            };
            let field = if path.is_empty() || path == "." {
                "campaign".to_string()
            } else {
                path
            };
            if syntax {
                bad(field, format!("not valid JSON: {inner}"))
            } else {
                bad(field, inner.to_string())
            }
        })?;
        Ok(spec)
    }

    /// The firmware scenario `index` tests: its own, else the campaign's, else `rust`.
    pub fn firmware_of(&self, index: usize) -> &str {
        self.scenarios
            .get(index)
            .and_then(|s| s.firmware.as_deref())
            .or(self.firmware.as_deref())
            .unwrap_or("rust")
    }

    /// The emulated line scenario `index` runs over: its own, else the campaign's.
    pub fn line_of(&self, index: usize) -> Option<crate::line::LineSpec> {
        self.scenarios.get(index).and_then(|s| s.line).or(self.line)
    }

    /// A firmware name is known and can run on the campaign's link.
    fn validate_firmware(&self, field: &str, name: Option<&str>) -> Result<(), SpecError> {
        let Some(name) = name else { return Ok(()) };
        if !FIRMWARES.contains(&name) {
            return Err(bad(
                field,
                format!(
                    "unknown firmware `{name}` (known: {})",
                    FIRMWARES.join(", ")
                ),
            ));
        }
        match self.link.capabilities().firmware {
            FirmwareChoice::Board => Err(bad(
                field,
                "on a serial link the board runs its own firmware: leave `firmware` out",
            )),
            FirmwareChoice::BuiltIn if name != BUILT_IN_FIRMWARE => Err(bad(
                field,
                format!("the `{name}` firmware runs as a process: use the pty link"),
            )),
            _ => Ok(()),
        }
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        if self.name.trim().is_empty() {
            return Err(bad("name", "must not be empty"));
        }
        check_len("name", &self.name, MAX_NAME_BYTES)?;
        requires::validate("requires", &self.requires)?;
        for (i, s) in self.scenarios.iter().enumerate() {
            requires::validate(&format!("scenarios[{i}].requires"), &s.requires)?;
        }
        if let Some(d) = &self.description {
            check_len("description", d, MAX_DESCRIPTION_BYTES)?;
        }
        self.plant.config()?;
        if !(1..=20_000).contains(&self.timing.rate_hz) {
            return Err(bad(
                "timing.rate_hz",
                format!("must be in 1..=20000, got {}", self.timing.rate_hz),
            ));
        }
        if let Some(reason) = super::link::budget_refusal(&self.link, self.timing.rate_hz) {
            return Err(bad("link", reason));
        }
        crate::line::validate_in(self)?;
        // The longest wait one lost reply may cost; a DUT silent for longer than the lockstep
        // loop's silence limit ends the run anyway.
        if !(1..=10_000).contains(&self.timing.reply_timeout_ms) {
            return Err(bad(
                "timing.reply_timeout_ms",
                format!("must be in 1..=10000, got {}", self.timing.reply_timeout_ms),
            ));
        }
        if let Some(ms) = self.timing.max_stall_ms
            && !(ms.is_finite() && ms > 0.0 && ms <= 10_000.0)
        {
            return Err(bad(
                "timing.max_stall_ms",
                format!("must be in (0, 10000] ms, got {ms}"),
            ));
        }
        if let Some(rate) = self.timing.max_overrun_rate
            && !(0.0..=1.0).contains(&rate)
        {
            return Err(bad(
                "timing.max_overrun_rate",
                format!("must be in [0, 1], got {rate}"),
            ));
        }
        if self.timing.mode == TimingMode::Realtime && self.timing.rate_hz > 10_000 {
            return Err(bad(
                "timing.rate_hz",
                format!(
                    "realtime runs go up to 10000 Hz, got {}",
                    self.timing.rate_hz
                ),
            ));
        }
        self.controller.validate("controller")?;
        crate::gate::spec::validate(&self.gate)?;
        self.validate_firmware("firmware", self.firmware.as_deref())?;
        self.sweep.validate()?;
        if self.scenarios.is_empty() {
            return Err(bad("scenarios", "at least one scenario is needed"));
        }
        for (i, s) in self.scenarios.iter().enumerate() {
            let path = format!("scenarios[{i}]");
            if s.name.trim().is_empty() {
                return Err(bad(format!("{path}.name"), "must not be empty"));
            }
            check_len(format!("{path}.name"), &s.name, MAX_NAME_BYTES)?;
            if !(s.duration_s.is_finite() && s.duration_s > 0.0 && s.duration_s <= MAX_DURATION_S) {
                return Err(bad(
                    format!("{path}.duration_s"),
                    format!("must be in (0, {MAX_DURATION_S}] s, got {}", s.duration_s),
                ));
            }
            if let Some(v) = s.x0.iter().find(|v| !v.is_finite()) {
                return Err(bad(
                    format!("{path}.x0"),
                    format!("must be finite, got {v}"),
                ));
            }
            if !(s.tilt_limit_deg.is_finite() && s.tilt_limit_deg > 0.0 && s.tilt_limit_deg < 90.0)
            {
                return Err(bad(
                    format!("{path}.tilt_limit_deg"),
                    format!("must be in (0, 90), got {}", s.tilt_limit_deg),
                ));
            }
            s.controller.validate(&format!("{path}.controller"))?;
            self.validate_firmware(&format!("{path}.firmware"), s.firmware.as_deref())?;
            if !(s.push_scale.is_finite() && (0.0..=100.0).contains(&s.push_scale)) {
                return Err(bad(
                    format!("{path}.push_scale"),
                    format!("must be in [0, 100], got {}", s.push_scale),
                ));
            }
            if s.faults.len() > MAX_FAULTS {
                return Err(bad(
                    format!("{path}.faults"),
                    format!(
                        "{} faults, more than the {MAX_FAULTS} a scenario may inject",
                        s.faults.len()
                    ),
                ));
            }
            for (j, f) in s.faults.iter().enumerate() {
                f.validate(&self.link)
                    .map_err(|reason| bad(format!("{path}.faults[{j}]"), reason))?;
            }
            let script = (s.disturbance.build())
                .map_err(|e| bad(disturbance_field(&path, &e), e.to_string()))?;
            super::criteria::validate(&s.criteria)
                .map_err(|e| bad(format!("{path}.criteria"), e.to_string()))?;
            check_step_stats(&path, s, &script)?;
        }
        Ok(())
    }
}

pub mod requires;
#[cfg(test)]
mod tests;
