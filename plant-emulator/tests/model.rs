//! The plant model checked against independent computations: the reference figures (computed
//! with another tool, docs/model.md), finite differences of the nonlinear model, energy
//! bookkeeping, closed-form equilibria, and a much finer integration step.

use nalgebra::{Matrix4, Vector4};
use proptest::prelude::*;
use wiprig_plant_emulator::dynamics::{Plant, PlantConfig, PlantError, PlantState, Push};
use wiprig_plant_emulator::{Input, Linearization, Params};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn reference_linearization_reproduces_the_published_figures() {
    let lin = Linearization::analytic(&Params::reference());
    let a_ref = [
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -34.37, -24.13, 34.37],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 11.35, 21.60, -11.35],
    ];
    for (i, (row, want_row)) in lin.a.iter().zip(a_ref).enumerate() {
        for (j, (got, want)) in row.iter().zip(want_row).enumerate() {
            // The figures are printed to 4 significant digits.
            assert!(close(*got, want, 0.006), "A[{i}][{j}] = {got}");
        }
    }
    let b_ref = [0.0, 34.575, 0.0, -11.42];
    let w_ref = [0.0, -0.0032, 0.0, -0.1465];
    for i in 0..4 {
        assert!(close(lin.b[i], b_ref[i], 0.006), "B[{i}] = {}", lin.b[i]);
        assert!(close(lin.w[i], w_ref[i], 0.00006), "W[{i}] = {}", lin.w[i]);
    }
}

#[test]
fn reference_open_loop_poles_match_and_are_roots_of_the_characteristic_polynomial() {
    let lin = Linearization::analytic(&Params::reference());
    let poles = lin.open_loop_poles().expect("Schur converges");
    let re: Vec<f64> = poles.iter().map(|p| p.re).collect();
    let expected = [3.32, 0.0, -3.07, -45.97];
    for (got, want) in re.iter().zip(expected) {
        assert!(close(*got, want, 0.006), "poles {re:?}");
    }
    assert!(
        poles.iter().all(|p| p.im.abs() < 1e-9),
        "all real: {poles:?}"
    );
    assert!(re[0] > 0.0, "one unstable pole");
    // Independent check: each pole is a root of det(A - s I) (relative to the scale of A^4).
    let a = lin.a_matrix();
    for p in &poles {
        let det = (a - Matrix4::identity() * p.re).determinant();
        assert!(det.abs() < 1e-6, "det(A - {} I) = {det}", p.re);
    }
}

#[test]
fn analytic_linearization_agrees_with_finite_differences_at_the_reference() {
    let p = Params::reference();
    let diff =
        Linearization::analytic(&p).max_abs_difference(&Linearization::finite_difference(&p, 1e-3));
    assert!(
        diff < 1e-10,
        "max |analytic - finite difference| = {diff:e}"
    );
}

fn scaled(base: f64) -> impl Strategy<Value = f64> {
    (0.5f64..1.5).prop_map(move |k| base * k)
}

prop_compose! {
    /// Parameter sets within +-50% of the reference, every symbol varied independently.
    fn random_params()(
        m_body in scaled(25.0), l in scaled(0.32), d in scaled(0.7), i_cg in scaled(2.0),
        m in scaled(2.0), r in scaled(0.15), j in scaled(0.025), j_m in scaled(5e-4),
        b_m in scaled(7e-4), k_t in scaled(0.07), k_e in scaled(0.07), r_m in scaled(0.1),
        n in scaled(14.0), g in scaled(9.81),
    ) -> Params {
        Params { M: m_body, l_cg: l, d, I_cg: i_cg, m, r, J: j, J_m: j_m, b_m, K_t: k_t, K_e: k_e,
                 R_m: r_m, n, V_max: 24.0, g }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn analytic_linearization_agrees_with_finite_differences_for_random_sets(p in random_params()) {
        prop_assume!(p.validate().is_ok());
        let analytic = Linearization::analytic(&p);
        let scale = analytic.a.iter().flatten().fold(1.0f64, |m, v| m.max(v.abs()));
        let diff = analytic.max_abs_difference(&Linearization::finite_difference(&p, 1e-3));
        prop_assert!(diff < 1e-9 * scale, "diff {diff:e} (scale {scale})");
    }
}

/// Pendulum on free wheels (amplifier off, frictionless): mechanical energy is conserved.
#[test]
fn energy_is_conserved_without_friction_and_without_motor_current() {
    let params = Params {
        b_m: 0.0,
        ..Params::reference()
    };
    let plant = Plant::new(PlantConfig::new(params));
    let mut s = PlantState {
        theta: 0.05,
        phi_dot: 3.0,
        theta_dot: -0.1,
        ..Default::default()
    };
    let input = Input {
        amplifier_enabled: false,
        ..Input::default()
    };
    let e0 = plant.energy(&s);
    let mut worst: f64 = 0.0;
    while s.theta.abs() < 1.0 {
        plant.step(&mut s, 1e-3, &input).unwrap();
        worst = worst.max((plant.energy(&s) - e0).abs());
        assert!(s.t < 10.0, "expected the free pendulum to fall");
    }
    // Energy scale is M g l ~ 78 J; RK4 at 1 ms keeps the drift at the 1e-9 level.
    assert!(worst < 1e-7, "energy drift {worst:e} J over {} s", s.t);
}

/// With the motors shorted through R_m (0 V), energy decays exactly by the dissipated power
/// beta (phi' - theta')^2: energy + integral of dissipation stays constant.
#[test]
fn energy_balance_holds_with_back_emf_braking() {
    let plant = Plant::reference();
    let beta = Params::reference().coefficients().beta;
    let mut s = PlantState {
        theta: 0.05,
        phi_dot: 3.0,
        theta_dot: -0.1,
        ..Default::default()
    };
    let dt = 1e-4;
    let e0 = plant.energy(&s);
    let mut dissipated = 0.0;
    let mut p_prev = beta * (s.phi_dot - s.theta_dot).powi(2);
    while s.theta.abs() < 0.8 && s.t < 5.0 {
        plant.step(&mut s, dt, &Input::voltage(0.0)).unwrap();
        let p = beta * (s.phi_dot - s.theta_dot).powi(2);
        dissipated += 0.5 * (p + p_prev) * dt; // trapezoid rule, O(dt^2)
        p_prev = p;
    }
    let residual = plant.energy(&s) + dissipated - e0;
    assert!(
        dissipated > 1.0,
        "the test must actually dissipate energy ({dissipated} J)"
    );
    assert!(
        residual.abs() < 1e-4,
        "energy balance residual {residual:e} J"
    );
}

/// A state-feedback gain by Ackermann's formula: an independent, textbook way to stabilize the
/// plant in tests without the firmware's LQR.
fn ackermann(lin: &Linearization, poles: [f64; 4]) -> [f64; 4] {
    let a = lin.a_matrix();
    let b = Vector4::from(lin.b);
    let ctrb = Matrix4::from_columns(&[b, a * b, a * a * b, a * a * a * b]);
    let mut phi_a = Matrix4::identity();
    for p in poles {
        phi_a *= a - Matrix4::identity() * p;
    }
    let last = ctrb
        .try_inverse()
        .expect("controllable")
        .row(3)
        .into_owned();
    let k = last * phi_a;
    [k[0], k[1], k[2], k[3]]
}

fn feedback(k: &[f64; 4], s: &PlantState) -> f64 {
    -(k[0] * s.phi + k[1] * s.phi_dot + k[2] * s.theta + k[3] * s.theta_dot)
}

#[test]
fn static_force_gives_the_exact_steady_lean() {
    let p = Params::reference();
    let plant = Plant::new(PlantConfig::new(p));
    let k = ackermann(&Linearization::analytic(&p), [-2.0, -3.0, -4.0, -5.0]);
    for weights in [1.0, 3.0, 6.0] {
        let force = weights * 0.5 * p.g; // weights of 0.5 kg hung at d
        let mut s = PlantState::default();
        for _ in 0..30_000 {
            let input = Input {
                push: Push::at_height(force, p.d),
                ..Input::voltage(feedback(&k, &s))
            };
            plant.step(&mut s, 1e-3, &input).unwrap();
        }
        let lhs = p.M * p.g * p.l_cg * s.theta.sin();
        let rhs = force * (p.d * s.theta.cos() + p.r);
        assert!(
            s.theta_dot.abs() < 1e-9 && s.phi_dot.abs() < 1e-8,
            "at rest"
        );
        assert!(
            (lhs - rhs).abs() < 1e-8 * rhs,
            "{weights} weights: {lhs} vs {rhs}"
        );
        // Small-angle figure of docs/model.md: about 3.04 deg per weight.
        let per_weight = s.theta.to_degrees() / weights;
        assert!(close(per_weight, 3.04, 0.08), "{per_weight} deg per weight");
    }
}

#[test]
fn open_loop_falls_and_the_fall_is_latched() {
    let plant = Plant::reference();
    let mut s = PlantState::tilted(0.01);
    let mut grew = false;
    for _ in 0..10_000 {
        plant.step(&mut s, 1e-3, &Input::voltage(0.0)).unwrap();
        grew |= s.theta > 0.1;
        if s.fallen {
            break;
        }
    }
    assert!(grew && s.fallen, "upright equilibrium is unstable");
    let fall = PlantConfig::DEFAULT_FALL_ANGLE_RAD;
    assert_eq!(s.theta, fall);
    let when = s.fell_at_s.unwrap();
    assert!(when > 0.5 && when < 5.0, "fell at {when} s");
    // Pitch stays pinned; the wheels still respond to the motor.
    for _ in 0..100 {
        plant.step(&mut s, 1e-3, &Input::voltage(12.0)).unwrap();
    }
    assert!(s.fallen && s.theta == fall && s.theta_dot == 0.0);
    assert_eq!(s.fell_at_s, Some(when));
    assert!(s.phi_dot > 0.0);
}

#[test]
fn configurable_fall_angle_is_detected() {
    let config = PlantConfig {
        fall_angle_rad: 0.3,
        ..PlantConfig::new(Params::reference())
    };
    let plant = Plant::new(config);
    let mut s = PlantState::tilted(-0.01);
    while !s.fallen && s.t < 5.0 {
        plant.step(&mut s, 1e-3, &Input::voltage(0.0)).unwrap();
    }
    assert!(s.fallen);
    assert_eq!(s.theta, -0.3);
}

fn closed_loop_run(substeps: u32, dt: f64, seconds: f64) -> PlantState {
    let p = Params::reference();
    let config = PlantConfig {
        substeps,
        ..PlantConfig::new(p)
    };
    let plant = Plant::new(config);
    let k = ackermann(&Linearization::analytic(&p), [-2.0, -3.0, -4.0, -5.0]);
    let mut s = PlantState {
        theta: 0.1,
        theta_dot: 0.5,
        ..Default::default()
    };
    // The controller samples every 1 ms regardless of the integration substeps.
    let steps = (seconds / dt).round() as usize;
    for _ in 0..steps {
        let v = feedback(&k, &s);
        plant
            .step(
                &mut s,
                dt,
                &Input {
                    push: Push::at_height(20.0, p.d),
                    ..Input::voltage(v)
                },
            )
            .unwrap();
    }
    s
}

#[test]
fn rk4_agrees_with_a_much_finer_step() {
    let coarse = closed_loop_run(1, 1e-3, 2.0);
    let half = closed_loop_run(2, 1e-3, 2.0);
    let fine = closed_loop_run(100, 1e-3, 2.0);
    let err = |s: &PlantState| {
        let x = s.x();
        let f = fine.x();
        (0..4).map(|i| (x[i] - f[i]).abs()).fold(0.0, f64::max)
    };
    let (e1, e2) = (err(&coarse), err(&half));
    assert!(e1 < 1e-6, "1 ms RK4 vs 10 us: {e1:e}");
    // Fourth order: halving the step divides the error by ~16.
    assert!(
        e1 / e2 > 10.0 && e1 / e2 < 22.0,
        "convergence ratio {}",
        e1 / e2
    );
}

#[test]
fn small_armature_inductance_converges_to_the_quasi_static_model() {
    let p = Params::reference();
    let plain = Plant::new(PlantConfig::new(p));
    let inductive = Plant::new(PlantConfig {
        armature_inductance_h: Some(1e-5),
        substeps: 20,
        ..PlantConfig::new(p)
    });
    let (mut a, mut b) = (PlantState::tilted(0.05), PlantState::tilted(0.05));
    for _ in 0..500 {
        plain.step(&mut a, 1e-3, &Input::voltage(3.0)).unwrap();
        inductive.step(&mut b, 1e-3, &Input::voltage(3.0)).unwrap();
    }
    assert!(
        (a.theta - b.theta).abs() < 1e-3 * a.theta.abs().max(1e-3),
        "{} vs {}",
        a.theta,
        b.theta
    );
    assert!((a.current_a[0] - b.current_a[0]).abs() < 0.02 * a.current_a[0].abs());
}

#[test]
fn inductance_is_energy_consistent_with_open_terminals() {
    let params = Params {
        b_m: 0.0,
        ..Params::reference()
    };
    let plant = Plant::new(PlantConfig {
        armature_inductance_h: Some(2e-4),
        ..PlantConfig::new(params)
    });
    let mut s = PlantState {
        theta: 0.02,
        phi_dot: 2.0,
        ..Default::default()
    };
    let off = Input {
        amplifier_enabled: false,
        ..Input::default()
    };
    let e0 = plant.energy(&s);
    for _ in 0..300 {
        plant.step(&mut s, 1e-3, &off).unwrap();
    }
    assert!((plant.energy(&s) - e0).abs() < 1e-8);
    assert_eq!(s.current_a, [0.0, 0.0]);
}

#[test]
fn voltage_saturates_at_v_max() {
    let plant = Plant::reference();
    let mut s = PlantState::default();
    let out = plant
        .step(
            &mut s,
            1e-3,
            &Input {
                voltage_v: [100.0, -3.0],
                ..Input::default()
            },
        )
        .unwrap();
    assert_eq!(out.applied_voltage_v, [24.0, -3.0]);
    assert!(out.saturated);
    let out = plant.step(&mut s, 1e-3, &Input::voltage(5.0)).unwrap();
    assert!(!out.saturated);
}

#[test]
fn bad_numbers_are_errors_not_panics() {
    let plant = Plant::reference();
    let mut s = PlantState::default();
    assert_eq!(
        plant.step(&mut s, 0.0, &Input::default()),
        Err(PlantError::BadTimeStep(0.0))
    );
    assert!(matches!(
        plant.step(&mut s, f64::NAN, &Input::default()),
        Err(PlantError::BadTimeStep(_))
    ));
    assert_eq!(
        plant.step(&mut s, 1e-3, &Input::voltage(f64::NAN)),
        Err(PlantError::NonFiniteInput("voltage_v"))
    );
    let push = Input {
        push: Push::at_height(f64::INFINITY, 0.7),
        ..Input::default()
    };
    assert_eq!(
        plant.step(&mut s, 1e-3, &push),
        Err(PlantError::NonFiniteInput("push"))
    );
    assert_eq!(
        s,
        PlantState::default(),
        "a refused step leaves the state untouched"
    );
    // A step far too large for RK4 diverges and says so instead of returning garbage.
    let mut s = PlantState::tilted(0.1);
    let mut result = Ok(());
    for _ in 0..200 {
        if let Err(e) = plant.step(&mut s, 10.0, &Input::voltage(24.0)) {
            result = Err(e);
            break;
        }
    }
    assert!(
        matches!(result, Err(PlantError::Diverged(_))) || s.fallen,
        "{result:?}"
    );
}

#[test]
fn stepping_is_deterministic() {
    let a = closed_loop_run(1, 1e-3, 1.0);
    let b = closed_loop_run(1, 1e-3, 1.0);
    assert_eq!(a.x().map(f64::to_bits), b.x().map(f64::to_bits));
}
