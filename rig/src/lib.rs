//! The rig engine: campaign specs and sweeps, links to the DUT, the lockstep and real-time
//! loops, faults, metrics and criteria, the rig's own timing budget, and what a host offers a
//! real-time loop. It knows nothing of HTTP or of a database: the server (its queue, store and
//! API), `wiprig run` and the benchmarks all drive it, and so can a rig agent on another host.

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
pub mod os;
pub mod presets;
pub mod realtime;
pub mod series;
pub mod spec;
pub mod sweep;
pub mod tap;
pub mod timing;
