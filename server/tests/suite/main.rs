//! The server's integration tests, one binary: each module was its own test file, and all of
//! them link the whole server, so one binary is built and linked once instead of thirty times
//! (most of the suite's build time and disk). nextest still runs every test in its own process,
//! so tests that set signals, limits or the working directory do not meet.

mod common;

mod amplification;
mod api;
mod bit_identity;
mod c_firmware;
mod check_host;
mod cli;
mod cli_edges;
mod faults;
mod fleet;
mod gate;
mod hardening_http;
mod line_realtime;
mod mcap;
mod mcu;
mod metrics;
mod metrics_table;
mod migrations;
mod openapi;
mod postgres_serve;
mod queue;
mod rig;
mod rig_budget;
mod robustness;
mod search;
mod search_api;
mod serve;
mod socat_serial;
mod storage_faults;
mod store;
mod sweep;
mod web;
