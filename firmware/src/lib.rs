//! Rust firmware of the wheeled-inverted-pendulum controller, and the tools that design it.
//!
//! - [`controller`] (no_std, no allocation, no clock): what the DSP does every sample: sensor
//!   processing from raw counts, the reduced-order disturbance observer, human-friendly motion
//!   control and LQR state feedback.
//! - [`session`] (no_std): the DUT side of the wire protocol around the controller.
//! - `design` (feature `std`): LQR via Riccati solvers, discretization, observer gains, and the
//!   C header for the fixed-point TMS320 build.

#![cfg_attr(not(feature = "std"), no_std)]

pub mod controller;

#[cfg(feature = "serial")]
pub mod command;
#[cfg(feature = "std")]
pub mod design;
#[cfg(feature = "std")]
pub mod reference;
#[cfg(feature = "serial")]
pub mod serial;
pub mod session;
