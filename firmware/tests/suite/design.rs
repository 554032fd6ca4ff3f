//! Design tools against independent computations: closed forms, a second algorithm, brute-force
//! recursions and integrations, and the reference table's figures.

use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use wiprig_firmware::design::*;
use wiprig_plant_emulator::{Linearization, Params};

fn reference() -> (Params, Linearization) {
    let p = Params::reference();
    (p, Linearization::analytic(&p))
}

fn m(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

fn wip_matrices(lin: &Linearization) -> (DMatrix<f64>, DMatrix<f64>) {
    (
        DMatrix::from_fn(4, 4, |i, j| lin.a[i][j]),
        DMatrix::from_column_slice(4, 1, &lin.b),
    )
}

fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

// ---------------------------------------------------------------------------------------------
// CARE
// ---------------------------------------------------------------------------------------------

#[test]
fn care_on_the_reference_model() {
    let (_, lin) = reference();
    let sol = lqr4(&lin, DesignSpec::DEFAULT_Q, 1.0).unwrap();
    assert!(sol.residual.relative < 1e-9, "{:?}", sol.residual);
    // Closed form for this plant: phi is a pure integrator (first column of A is zero), so the
    // (1,1) entry of the CARE reduces to (B'P e1)^2 / R = q_phi: K_phi = -sqrt(q_phi / R).
    assert!((sol.k[0] + 10.0).abs() < 1e-9, "K = {:?}", sol.k);
    // Independent tool (SciPy solve_continuous_are, Q = diag(100, 7.3, 1, 1), R = 1).
    let scipy = [
        -10.0,
        -9.452_984_296_164_83,
        -132.3810458919906,
        -34.707146819544846,
    ];
    for (k, s) in sol.k.iter().zip(scipy) {
        assert!(
            (k - s).abs() < 1e-8 * s.abs().max(1.0),
            "K {:?} vs {scipy:?}",
            sol.k
        );
    }
    assert!(sol.closed_loop_poles.iter().all(|p| p.re < 0.0));
    let fast = sol.closed_loop_poles.last().unwrap();
    assert!((fast.re + 104.66101629950003).abs() < 1e-6, "{fast:?}");
}

#[test]
fn double_integrator_closed_form() {
    let a = m(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = m(2, 1, &[0.0, 1.0]);
    let sol = lqr(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
    let s3 = 3f64.sqrt();
    assert!(
        rel(&sol.p, &m(2, 2, &[s3, 1.0, 1.0, s3])) < 1e-13,
        "{}",
        sol.p
    );
    assert!(rel(&sol.k, &m(1, 2, &[1.0, s3])) < 1e-13);
    assert!(sol.residual.relative < 1e-14);
}

#[test]
fn scalar_care_closed_form() {
    // 2 a P - b^2 P^2 / r + q = 0  =>  P = r (a + sqrt(a^2 + b^2 q / r)) / b^2
    for &(a, b, q, r) in &[
        (1.0, 1.0, 1.0, 1.0),
        (-2.0, 0.5, 3.0, 0.1),
        (5.0, 2.0, 0.0, 1.0),
        (0.0, 1e-2, 1e4, 1e-3),
        (30.0, 7.0, 1e-6, 50.0),
    ] {
        let sol = lqr(
            &m(1, 1, &[a]),
            &m(1, 1, &[b]),
            &m(1, 1, &[q]),
            &m(1, 1, &[r]),
        )
        .unwrap();
        let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        let got = sol.p[(0, 0)];
        assert!(
            (got - exact).abs() <= 1e-12 * exact.abs().max(1e-300),
            "{a} {b} {q} {r}: {got} vs {exact}"
        );
    }
}

/// A stabilizing gain for the reference model that is not the target LQR: the LQR of other
/// weights (any stabilizing K0 works for Newton-Kleinman).
fn other_gain(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    lqr(
        a,
        b,
        &(DMatrix::identity(n, n) * 3.0),
        &(DMatrix::identity(b.ncols(), b.ncols()) * 0.5),
    )
    .unwrap()
    .k
}

#[test]
fn sign_function_and_newton_kleinman_agree_on_the_reference() {
    let (_, lin) = reference();
    let (a, b) = wip_matrices(&lin);
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&DesignSpec::DEFAULT_Q));
    let r = DMatrix::identity(1, 1);
    let (p_sign, iters) = care_sign_function(&a, &b, &q, &r, &CareOptions::default()).unwrap();
    assert!(iters < 30, "sign iterations {iters}");
    let (p_nk, _, steps) = newton_kleinman(&a, &b, &q, &r, &other_gain(&a, &b), 50, 1e-13).unwrap();
    assert!(steps < 50, "Newton-Kleinman did not settle");
    assert!(
        rel(&p_sign, &p_nk) < 1e-9,
        "sign vs NK: {:.3e}",
        rel(&p_sign, &p_nk)
    );
    assert!(care_residual(&a, &b, &q, &r, &p_nk).unwrap().relative < 1e-12);
}

/// Random (generically stabilizable) systems: A with entries in [-3, 3] (often unstable), B and
/// Q = C'C + 0.1 I random; R random SPD.
fn random_system() -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)>
{
    (2usize..=6, 1usize..=2).prop_flat_map(|(n, k)| {
        (
            prop::collection::vec(-3.0..3.0f64, n * n),
            prop::collection::vec(-2.0..2.0f64, n * k),
            prop::collection::vec(-1.0..1.0f64, n * n),
            prop::collection::vec(-1.0..1.0f64, k * k),
        )
            .prop_map(move |(a, b, c, s)| {
                let c = DMatrix::from_row_slice(n, n, &c);
                let s = DMatrix::from_row_slice(k, k, &s);
                (
                    DMatrix::from_row_slice(n, n, &a),
                    DMatrix::from_row_slice(n, k, &b),
                    c.transpose() * &c + DMatrix::identity(n, n) * 0.1,
                    s.transpose() * &s + DMatrix::identity(k, k) * 0.2,
                )
            })
    })
}

/// Smallest singular value of the controllability matrix, relative to the largest: systems
/// closer than this to uncontrollable are ill-posed for any solver and are skipped.
fn controllability(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    let mut c = DMatrix::zeros(n, n * b.ncols());
    let mut blk = b.clone();
    for i in 0..n {
        c.view_mut((0, i * b.ncols()), (n, b.ncols()))
            .copy_from(&blk);
        blk = a * blk;
    }
    let sv = c.singular_values();
    sv.min() / sv.max()
}

proptest! {
    #![proptest_config(Config { cases: 200, rng_seed: RngSeed::Fixed(0x5eed_2024), failure_persistence: None, ..Config::default() })]

    #[test]
    fn care_random_systems((a, b, q, r) in random_system()) {
        prop_assume!(controllability(&a, &b) > 1e-6);
        let sol = lqr(&a, &b, &q, &r).unwrap();
        prop_assert!(sol.residual.relative < 1e-9, "residual {:?}", sol.residual);
        prop_assert!(sol.closed_loop_poles.iter().all(|p| p.re < 0.0));
        // Newton-Kleinman from another stabilizing gain reaches the same P.
        let (p_nk, _, _) = newton_kleinman(&a, &b, &q, &r, &other_gain(&a, &b), 60, 1e-15).unwrap();
        prop_assert!(rel(&sol.p, &p_nk) < 1e-8, "sign+NK vs NK: {:.3e}", rel(&sol.p, &p_nk));
    }
}

#[test]
fn unstabilizable_systems_are_refused() {
    // Unstable A, B = 0.
    let a = m(2, 2, &[1.0, 0.0, 0.0, -1.0]);
    let b = DMatrix::zeros(2, 1);
    let (q, r) = (DMatrix::identity(2, 2), DMatrix::identity(1, 1));
    assert!(lqr(&a, &b, &q, &r).is_err());
    assert!(dlqr(&(&a * 0.1).exp(), &b, &q, &r).is_err());
    // The unstable mode not reachable through B.
    let b2 = m(2, 1, &[0.0, 1.0]);
    assert!(lqr(&a, &b2, &q, &r).is_err());
    // Undetectable: an imaginary-axis mode unseen by Q (H has eigenvalues on the axis).
    let osc = m(2, 2, &[0.0, 1.0, -1.0, 0.0]);
    assert!(lqr(&osc, &DMatrix::zeros(2, 1), &DMatrix::zeros(2, 2), &r).is_err());
    // Bad inputs.
    assert!(lqr(&a, &b2, &q, &DMatrix::zeros(1, 1)).is_err());
    assert!(lqr(&a, &b2, &m(2, 2, &[1.0, 2.0, 0.0, 1.0]), &r).is_err());
    assert!(lqr(&m(2, 2, &[f64::NAN, 0.0, 0.0, 1.0]), &b2, &q, &r).is_err());
    assert!(lqr(&a, &DMatrix::zeros(3, 1), &q, &r).is_err());
    let spec = DesignSpec {
        r: -1.0,
        ..DesignSpec::default()
    };
    assert!(design(&Params::reference(), &spec).is_err());
}

// ---------------------------------------------------------------------------------------------
// Discretization and DARE
// ---------------------------------------------------------------------------------------------

#[test]
fn zoh_matches_a_fine_rk4_integration() {
    let (_, lin) = reference();
    let (a, _) = wip_matrices(&lin);
    for t in [1e-3, 2e-2] {
        let d = DiscreteLinearization::new(&lin, t).unwrap();
        // X = [x from each unit state | x from u = 1 | x from F_d = 1] over [0, t]:
        // X' = A X + [0 | B | W], X(0) = [I | 0 | 0], by 20000 RK4 steps.
        let mut c = DMatrix::zeros(4, 6);
        c.set_column(4, &nalgebra::DVector::from_row_slice(&lin.b));
        c.set_column(5, &nalgebra::DVector::from_row_slice(&lin.w));
        let f = |x: &DMatrix<f64>| &a * x + &c;
        let mut x = DMatrix::<f64>::identity(4, 6);
        let h = t / 20_000.0;
        for _ in 0..20_000 {
            let k1 = f(&x);
            let k2 = f(&(&x + &k1 * (h / 2.0)));
            let k3 = f(&(&x + &k2 * (h / 2.0)));
            let k4 = f(&(&x + &k3 * h));
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        let zoh = DMatrix::from_fn(4, 6, |i, j| match j {
            0..4 => d.a_d[i][j],
            4 => d.b_d[i],
            _ => d.w_d[i],
        });
        for (z, r) in zoh.iter().zip(x.iter()) {
            assert!(
                (z - r).abs() <= 1e-11 * (1.0 + r.abs()),
                "T={t}: {zoh} vs {x}"
            );
        }
    }
}

#[test]
fn matrix_exponential_matches_the_taylor_series() {
    // Small norm: the series converges fast and is its own independent reference.
    let a = m(3, 3, &[0.1, -0.3, 0.2, 0.05, -0.2, 0.4, -0.1, 0.0, 0.3]);
    let mut sum = DMatrix::identity(3, 3);
    let mut term = DMatrix::identity(3, 3);
    for k in 1..30 {
        term = &term * &a / k as f64;
        sum += &term;
    }
    assert!(rel(&a.exp(), &sum) < 1e-14);
}

#[test]
fn dare_scalar_closed_form_and_riccati_recursion() {
    // Scalar: P = a^2 P - a^2 b^2 P^2 / (r + b^2 P) + q  =>  b^2 P^2 + (r (1 - a^2) - q b^2) P - q r = 0.
    for &(a, b, q, r) in &[
        (1.2, 1.0, 1.0, 1.0),
        (0.5, 0.3, 2.0, 0.1),
        (-3.0, 2.0, 1e-3, 10.0),
    ] {
        let sol = dlqr(
            &m(1, 1, &[a]),
            &m(1, 1, &[b]),
            &m(1, 1, &[q]),
            &m(1, 1, &[r]),
        )
        .unwrap();
        let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
        let exact = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        assert!(
            (sol.p[(0, 0)] - exact).abs() < 1e-12 * exact,
            "{} vs {exact}",
            sol.p[(0, 0)]
        );
    }
    // The reference model at 1 kHz against the plain Riccati recursion run to convergence.
    let (_, lin) = reference();
    let t = 1e-3;
    let d = DiscreteLinearization::new(&lin, t).unwrap();
    let a = DMatrix::from_fn(4, 4, |i, j| d.a_d[i][j]);
    let b = DMatrix::from_column_slice(4, 1, &d.b_d);
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&DesignSpec::DEFAULT_Q)) * t;
    let r = DMatrix::identity(1, 1) * t;
    let sol = dlqr(&a, &b, &q, &r).unwrap();
    assert!(sol.residual.relative < 1e-9, "{:?}", sol.residual);
    assert!(sol.iterations < 30, "SDA took {}", sol.iterations);
    let mut p = q.clone();
    for _ in 0..20_000 {
        let k = dare::discrete_gain(&a, &b, &r, &p).unwrap();
        // Joseph form (A - BK)' P (A - BK) + K' R K + Q: keeps P symmetric positive definite.
        let acl = &a - &b * &k;
        p = acl.transpose() * &p * &acl + k.transpose() * &r * &k + &q;
    }
    assert!(
        rel(&sol.p, &p) < 1e-8,
        "SDA vs recursion {:.3e}",
        rel(&sol.p, &p)
    );
    assert!(sol.closed_loop_poles.iter().all(|z| z.abs < 1.0));
}

#[test]
fn discrete_gain_converges_to_the_continuous_gain() {
    let (_, lin) = reference();
    let q = DesignSpec::DEFAULT_Q;
    let kc = lqr4(&lin, q, 1.0).unwrap().k;
    let mut errs = vec![];
    for t in [1e-2, 1e-3, 1e-4] {
        let d = DiscreteLinearization::new(&lin, t).unwrap();
        let kd = dlqr4(&d, q.map(|v| v * t), t).unwrap();
        assert!(kd.residual.relative < 1e-9, "T={t}: {:?}", kd.residual);
        let err = (0..4)
            .map(|i| (kd.k[i] - kc[i]).powi(2))
            .sum::<f64>()
            .sqrt()
            / kc.iter().map(|v| v * v).sum::<f64>().sqrt();
        errs.push(err);
    }
    // O(T): each decade of T takes a decade off the difference.
    assert!(
        errs[0] > 5.0 * errs[1] && errs[1] > 5.0 * errs[2],
        "{errs:?}"
    );
    assert!(errs[2] < 5e-3, "{errs:?}");
}

// ---------------------------------------------------------------------------------------------
// Observer
// ---------------------------------------------------------------------------------------------

#[test]
fn observer_gains_place_the_pole_and_match_the_table() {
    let (p, lin) = reference();
    for choice in ObserverChoice::ALL {
        for pole in [1.0, 20.0, 300.0] {
            let l = observer_gain(&p, &lin, choice, pole).unwrap();
            let lw: f64 = (0..4).map(|i| l[i] * lin.w[i]).sum();
            assert!((lw - pole).abs() < 1e-12 * pole, "{choice}: L W = {lw}");
        }
    }
    // docs/model.md, p = 20: vector, noise*, N per V, N per deg pitch bias.
    // (choice, vector, (noise*, half a unit of its last printed digit), N/V, N/deg)
    #[rustfmt::skip]
    let table = [
        (ObserverChoice::MinNorm, [0.0, -3.02, 0.0, -136.45], (2.75, 0.005), -72.7, 2.51),
        (ObserverChoice::WheelRow, [0.0, -119.8, 0.0, -133.87], (12.3, 0.05), 130.7, 0.0),
        (ObserverChoice::Moment, [0.0, -44.76, 0.0, -135.53], (5.2, 0.05), 0.0, 1.61),
    ];
    for (choice, vector, (noise, noise_half_ulp), per_v, per_deg) in table {
        let l = observer_gain(&p, &lin, choice, 20.0).unwrap();
        for i in 0..4 {
            // To the printed digits: within half a unit of the last printed decimal.
            assert!((l[i] - vector[i]).abs() <= 0.005, "{choice}: L = {l:?}");
        }
        let s = Sensitivities::new(&lin, &l, Sensitivities::TABLE_SIGMA);
        let printed = |got: f64, want: f64, half_ulp: f64| (got - want).abs() <= half_ulp;
        assert!(
            printed(s.noise_std_n, noise, noise_half_ulp),
            "{choice} noise {}",
            s.noise_std_n
        );
        assert!(
            printed(s.n_per_volt, per_v, 0.05),
            "{choice} N/V {}",
            s.n_per_volt
        );
        assert!(
            printed(s.n_per_deg_pitch_bias, per_deg, 0.005),
            "{choice} N/deg {}",
            s.n_per_deg_pitch_bias
        );
    }
    // The closed forms behind the moment and wheel-row choices (module docs of `observer`).
    let c = p.coefficients();
    let l = observer_gain(&p, &lin, ObserverChoice::Moment, 20.0).unwrap();
    assert!((l[1] + 20.0 * (c.e11 + c.e12_0) / (p.r + p.d)).abs() < 1e-12);
    let s = Sensitivities::new(&lin, &l, Sensitivities::TABLE_SIGMA);
    assert!(
        (s.n_per_deg_pitch_bias - c.mgl / (p.r + p.d) * std::f64::consts::PI / 180.0).abs() < 1e-12
    );
    assert!(s.n_per_volt.abs() < 1e-12);
}

/// Runs the discrete closed loop (K_d, ZOH model) with a constant push `f_d` for `settle` steps,
/// then the observer for `n` more steps started at F_hat = 0, feeding it `u + dv`.
/// Returns the estimation errors F_hat - F_d and a_z.
fn observe(spec: DesignSpec, f_d: f64, settle: usize, n: usize, dv: f64) -> (Vec<f64>, f64) {
    observe_with(spec, false, f_d, settle, n, dv)
}

/// [`observe`], optionally with [`ObserverCoefficients::exact_for_zoh_plant`].
fn observe_with(
    spec: DesignSpec,
    exact: bool,
    f_d: f64,
    settle: usize,
    n: usize,
    dv: f64,
) -> (Vec<f64>, f64) {
    let d = design(&Params::reference(), &spec).unwrap();
    let o = &d.observer;
    let obs = if exact {
        ObserverCoefficients::exact_for_zoh_plant(&d.discrete, o.l, o.pole, o.choice).unwrap()
    } else {
        o.discrete
    };
    let mut x = [0.0; 4];
    let u_of = |x: &[f64; 4]| -(0..4).map(|j| d.k_d[j] * x[j]).sum::<f64>();
    for _ in 0..settle {
        x = d.discrete.step(&x, u_of(&x), f_d);
    }
    let mut z = obs.initial_z(&x, 0.0);
    let mut errs = vec![];
    for _ in 0..n {
        errs.push(obs.estimate(z, &x) - f_d);
        let u = u_of(&x);
        z = obs.step(z, &x, u + dv);
        x = d.discrete.step(&x, u, f_d);
    }
    (errs, obs.a_z)
}

fn spec_with(choice: ObserverChoice, rate_hz: f64) -> DesignSpec {
    DesignSpec {
        observer_gain: choice,
        rate_hz,
        ..DesignSpec::default()
    }
}

#[test]
fn discrete_observer_error_decays_by_exp_minus_pt_per_step() {
    for choice in ObserverChoice::ALL {
        // Plant in steady state: y is constant over every period, the ZOH is exact.
        let (e, a_z) = observe(spec_with(choice, 1000.0), 10.0, 20_000, 500, 0.0);
        assert!((a_z - (-20.0f64 * 1e-3).exp()).abs() < 1e-15);
        for (k, ek) in e.iter().enumerate() {
            let want = -10.0 * a_z.powi(k as i32);
            assert!((ek - want).abs() < 1e-9, "{choice} k={k}: {ek} vs {want}");
        }
        // A push starting with the observer, plant in transient: y varies within each period,
        // which the ZOH of the observer's input ignores; O(T^2) per step, O(T) accumulated
        // over the observer's 1/(pT) step memory. So: close at 1 kHz, ~10x closer at 10 kHz.
        let worst = |rate: f64| {
            let (e, a_z) = observe(spec_with(choice, rate), 10.0, 0, (0.3 * rate) as usize, 0.0);
            e.iter()
                .enumerate()
                .map(|(k, ek)| (ek + 10.0 * a_z.powi(k as i32)).abs())
                .fold(0.0, f64::max)
        };
        let (w1, w10) = (worst(1000.0), worst(10_000.0));
        println!(
            "{choice}: worst transient deviation from exp(-p T k): {w1:.4} N at 1 kHz, {w10:.5} N at 10 kHz (of 10 N)"
        );
        assert!(w1 < 0.4, "{choice} transient at 1 kHz: {w1}");
        assert!(w10 < 0.15 * w1, "{choice}: not O(T): {w1} -> {w10}");
    }
}

#[test]
fn observer_exact_for_the_zoh_plant_decays_exactly_in_transients() {
    for choice in ObserverChoice::ALL {
        let (e, a_z) = observe_with(spec_with(choice, 1000.0), true, 10.0, 0, 300, 0.0);
        for (k, ek) in e.iter().enumerate() {
            let want = -10.0 * a_z.powi(k as i32);
            assert!((ek - want).abs() < 1e-9, "{choice} k={k}: {ek} vs {want}");
        }
    }
    // The price: the moment gain's voltage insensitivity is no longer exact (O(T^2), tiny).
    let e = observe_with(
        spec_with(ObserverChoice::Moment, 1000.0),
        true,
        10.0,
        20_000,
        3000,
        1.0,
    )
    .0;
    let shift = *e.last().unwrap();
    assert!(
        shift != 0.0 && shift.abs() < 1e-3,
        "moment, exact-for-plant: {shift} N/V"
    );
}

#[test]
fn moment_gain_ignores_a_voltage_offset_min_norm_does_not() {
    let dv = 0.5;
    let steady = |choice| {
        *observe(spec_with(choice, 1000.0), 10.0, 20_000, 3000, dv)
            .0
            .last()
            .unwrap()
    };
    let moment = steady(ObserverChoice::Moment);
    assert!(moment.abs() < 1e-9, "moment shifted by {moment} N");
    let min_norm = steady(ObserverChoice::MinNorm);
    assert!(
        (min_norm - (-72.69 * dv)).abs() < 0.05,
        "min-norm shifted by {min_norm} N"
    );
    let wheel = steady(ObserverChoice::WheelRow);
    assert!(
        (wheel - 130.67 * dv).abs() < 0.05,
        "wheel-row shifted by {wheel} N"
    );
}

// ---------------------------------------------------------------------------------------------
// The default design against the reference figures
// ---------------------------------------------------------------------------------------------

#[test]
fn default_design_reproduces_the_reference_figures() {
    let p = Params::reference();
    let d = design(&p, &DesignSpec::default()).unwrap();
    assert!(d.residual < 1e-9 && d.dare_residual < 1e-9);
    assert!(d.closed_loop_poles.iter().all(|z| z.re < 0.0));
    assert!(d.discrete_closed_loop_poles.iter().all(|z| z.abs < 1.0));
    // One 0.5 kg weight at d: 3.04 deg of lean and about -0.70 rad of phi.
    let ss = steady_state_under_push(&p, &d.k, 0.5 * 9.81).unwrap();
    assert!((ss.theta.to_degrees() - 3.04).abs() < 0.01, "{ss:?}");
    assert!((ss.phi + 0.70).abs() < 0.005, "{ss:?}");
    // 1 s, 50 N half-sine push at d, no HFMC: peaks near 31 deg (outside the 20 deg bound).
    let r = half_sine_push_response(&p, &d.k, 50.0, 1.0, 4.0, 1e-3).unwrap();
    assert!(!r.fell && (30.0..33.0).contains(&r.peak_pitch_deg), "{r:?}");
    // The discrete gain does the same job at 1 kHz.
    let rd = half_sine_push_response(&p, &d.k_d, 50.0, 1.0, 4.0, 1e-3).unwrap();
    assert!((rd.peak_pitch_deg - r.peak_pitch_deg).abs() < 1.0, "{rd:?}");
}

#[test]
fn design_serializes_with_the_documented_keys() {
    let d = design(&Params::reference(), &DesignSpec::default()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&d.to_json()).unwrap();
    for key in [
        "K",
        "K_d",
        "closed_loop_poles",
        "residual",
        "discrete_closed_loop_poles",
        "observer",
        "spec",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["observer"]["choice"], "moment");
    assert!(v["discrete_closed_loop_poles"][0]["abs"].as_f64().unwrap() < 1.0);
    let spec: DesignSpec =
        serde_json::from_str(r#"{"q": [1, 2, 3, 4], "observer_gain": "min-norm"}"#).unwrap();
    assert_eq!(spec.r, 1.0);
    assert_eq!(spec.observer_gain, ObserverChoice::MinNorm);
    assert!(serde_json::from_str::<DesignSpec>(r#"{"Q": [1, 2, 3, 4]}"#).is_err());
    assert_eq!(
        "wheel-row".parse::<ObserverChoice>().unwrap(),
        ObserverChoice::WheelRow
    );
}
