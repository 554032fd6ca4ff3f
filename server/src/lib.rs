//! The wiprig server: the campaign queue ([`runner`]), the SQLite store ([`store`], which
//! knows only its own records), the REST API with the dashboard ([`api`], [`web`]) and the
//! command line ([`cli`]); the `wiprig` binary is a thin shell over [`cli::main`].
//!
//! A campaign's path through it: the API (or `wiprig run`) parses a spec and has the rig's
//! planner turn it into runs; the store keeps the campaign and its runs; the runner carries
//! each run out on the rig with a sink that streams its chunks to the store and its rows to
//! live viewers, then stores its end ([`runner::record`] maps the rig's result to the store's
//! record, in one place). The rig engine itself is the `wiprig-rig` crate, re-exported here as
//! [`rig`] so that one path names it everywhere; the benchmarks are the `wiprig-bench` crate.

pub mod agent;
pub mod api;
pub mod cli;
pub mod config;
pub mod json_strict;
pub mod runner;
pub mod simulate;
pub mod store;
pub mod web;

pub use wiprig_rig as rig;
