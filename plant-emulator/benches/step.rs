//! One plant step (RK4, one substep, quasi-static currents): the inner loop of every run.
//! Target: well under 200 ns. Compared in the same run with 4 substeps and with armature
//! inductance, so the cost of each refinement is a ratio, not a bare time.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wiprig_plant_emulator::dynamics::{Plant, PlantConfig, PlantState, Push};
use wiprig_plant_emulator::{Input, Params};

fn bench_step(c: &mut Criterion) {
    let base = PlantConfig::new(Params::reference());
    let variants = [
        ("rk4_1_substep", base),
        (
            "rk4_4_substeps",
            PlantConfig {
                substeps: 4,
                ..base
            },
        ),
        (
            "rk4_1_substep_inductance",
            PlantConfig {
                armature_inductance_h: Some(1e-4),
                ..base
            },
        ),
    ];
    let mut group = c.benchmark_group("plant_step");
    for (name, config) in variants {
        let plant = Plant::new(config);
        let input = Input {
            push: Push::at_height(10.0, 0.7),
            ..Input::voltage(1.0)
        };
        group.bench_function(name, |b| {
            let mut s = PlantState::tilted(0.01);
            b.iter(|| {
                // Reset now and then so the open-loop state never runs away to the fall angle.
                if s.t > 0.2 {
                    s = PlantState::tilted(0.01);
                }
                black_box(
                    plant
                        .step(&mut s, black_box(1e-3), black_box(&input))
                        .unwrap(),
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
