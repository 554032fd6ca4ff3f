//! Runs N plant steps (RK4, one substep) for instruction counting under
//! `valgrind --tool=callgrind`, which is repeatable on a noisy machine where wall time is not:
//! `cargo build --release -p wiprig-plant-emulator --example step_cost &&
//!  valgrind --tool=callgrind target/release/examples/step_cost 100000`
//! then divide the total instruction count by N.

use std::hint::black_box;
use wiprig_plant_emulator::{Input, Plant, PlantState, Push};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let plant = Plant::reference();
    let input = Input {
        push: Push::at_height(10.0, 0.7),
        ..Input::voltage(1.0)
    };
    let mut s = PlantState::tilted(0.01);
    let mut acc = 0.0;
    for _ in 0..n {
        if s.t > 0.2 {
            s = PlantState::tilted(0.01);
        }
        acc += plant
            .step(&mut s, black_box(1e-3), black_box(&input))
            .unwrap()
            .kinematics
            .theta_ddot;
    }
    println!("{n} steps, checksum {acc:.6}");
}
