//! The rig engine: everything between a campaign spec and a run's result, with no HTTP and no
//! database. The server (its queue, store and API), `wiprig run`, the benchmarks and a rig agent
//! on another host all drive it the same way:
//!
//! 1. [`plan::Plan::build`] validates a [`spec::CampaignSpec`] once, applies the caller's
//!    limits, checks the link budget and expands the [`sweep`] into [`plan::PlannedRun`]s;
//! 2. [`campaign::run`] opens a [`link`] to a fresh DUT and runs one planned run in the
//!    [`lockstep`] or the [`realtime`] loop, which share one period (`period`: the emulation
//!    of the robot, the injected [`faults`] as hooks, the DUT session) and differ only in their
//!    clock;
//! 3. the run emits live rows, full-rate chunks and its end through a [`sink::RunSink`], and
//!    returns a [`result::RunResult`]: [`metrics`] (one table of every metric), [`criteria`]
//!    verdicts, and, for a real-time run, the rig's own timing against its [`budget`].
//!
//! [`os`] holds what the operating system gives a real-time loop (scheduling, pinning, core
//! isolation, CPU wake-up latency) and [`host`] what `wiprig check-host` measures of it.

pub mod budget;
pub mod campaign;
mod cpu_latency;
pub mod criteria;
mod dut;
mod emulation;
pub mod error;
pub mod export;
pub mod faults;
pub mod gate;
pub mod host;
mod isolation;
pub mod line;
pub mod link;
pub mod lockstep;
pub mod metrics;
pub mod os;
mod period;
pub mod plan;
pub mod presets;
pub mod realtime;
mod recorder;
pub mod result;
pub mod robustness;
pub mod search;
pub mod series;
pub mod sink;
pub mod spec;
pub mod sweep;
pub mod timing;
