//! The wheeled inverted pendulum (WIP) emulator: parameters, nonlinear dynamics, linearization,
//! sensors at the raw level the DSP sees, and disturbance scripts.
//!
//! Pure by design (like rapier/nalgebra): every function takes explicit state and `dt`; there is
//! no clock, no I/O and no global state, and noise comes from a seeded, named RNG, so a run is
//! reproducible bit for bit. The wall clock lives only in the rig's real-time loop.
//!
//! Sign conventions follow the paper (see `docs/model.md`): `phi` is the absolute wheel
//! angle (positive rolling toward +x), `theta` the pitch from vertical in the same rotational sense
//! (positive leaning toward +x), and the disturbance force `F_d` is positive when it points toward
//! **-x**, so a static positive `F_d` makes the robot lean forward into it.

pub mod disturbance;
pub mod dynamics;
pub mod linearize;
pub mod params;
pub mod rng;
pub mod sensors;

pub use disturbance::{DisturbanceError, DisturbanceScript, ScriptSpec};
pub use dynamics::{
    Input, Kinematics, Plant, PlantConfig, PlantError, PlantState, Push, SinCos, StepOutput,
};
pub use linearize::{Linearization, Pole};
pub use params::{ParamError, Params, UpperWeight};
pub use sensors::{RawSensors, SensorConfig, SensorContext, SensorScales, Sensors};
