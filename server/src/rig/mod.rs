//! The rig engine: links to the DUT, the lockstep loop, metrics and criteria, campaign specs and
//! presets. Usable without the HTTP server (`wiprig run`).

pub mod budget;
pub mod campaign;
mod cpu_latency;
pub mod criteria;
mod exchange;
pub mod faults;
pub mod host;
mod isolation;
pub mod link;
pub mod lockstep;
pub mod metrics;
pub mod presets;
pub mod realtime;
pub mod series;
pub mod spec;
pub mod sweep;
pub mod tap;
pub mod timing;
