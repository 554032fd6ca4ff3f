//! wiprig server library: the command line, and (in later modules) the rig engine, campaign
//! runner, SQLite store and REST API. The `wiprig` binary is a thin shell over [`cli::main`].

pub mod api;
pub mod bench;
pub mod cli;
pub mod config;
pub mod json_strict;
pub mod rig;
pub mod runner;
pub mod simulate;
pub mod store;
pub mod web;
