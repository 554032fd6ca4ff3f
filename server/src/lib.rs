//! The wiprig server: the campaign runner and its queue, the SQLite store, the REST API with
//! the dashboard, the benchmarks, and the command line. The `wiprig` binary is a thin shell over
//! [`cli::main`]. The rig engine itself (specs, links, loops, metrics, criteria) is the
//! `wiprig-rig` crate, re-exported here as [`rig`] so that one path names it everywhere.

pub mod api;
pub mod bench;
pub mod cli;
pub mod config;
pub mod json_strict;
pub mod runner;
pub mod simulate;
pub mod store;
pub mod web;

pub use wiprig_rig as rig;
