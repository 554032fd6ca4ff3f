//! The loop's delay margin, from the delayed ZOH model's spectral radius, against a second
//! method: the continuous model integrated by RK4 with the command applied late. Just inside
//! the margin the loop settles; just outside it diverges.

use wiprig_firmware::design::delay::{delay_margin, simulate, spectral_radius};
use wiprig_firmware::design::{DesignSpec, design};
use wiprig_plant_emulator::Params;

fn reference(rate_hz: f64) -> wiprig_firmware::design::Design {
    let spec = DesignSpec {
        rate_hz,
        ..DesignSpec::default()
    };
    design(&Params::reference(), &spec).unwrap()
}

#[test]
fn without_delay_the_radius_is_the_designs_slowest_pole() {
    let d = reference(1000.0);
    let rho = spectral_radius(&d.model, d.discrete.t, &d.k_d, 0.0).unwrap();
    let slowest = d
        .discrete_closed_loop_poles
        .iter()
        .map(|p| p.abs)
        .fold(0.0, f64::max);
    assert!((rho - slowest).abs() < 1e-9, "{rho} vs {slowest}");
    assert!(rho < 1.0);
}

#[test]
fn the_margin_is_the_boundary_a_simulation_finds_within_one_period() {
    for rate in [1000.0, 500.0] {
        let d = reference(rate);
        let t = d.discrete.t;
        let m = delay_margin(&d.model, t, &d.k_d, 200.0).unwrap();
        let margin = m.periods.expect("a finite margin");
        eprintln!(
            "{rate} Hz: delay margin {margin:.3} periods ({:.2} ms)",
            margin * t * 1e3
        );
        assert!(margin > 1.0, "{rate} Hz: {margin}");
        // Spectral radius: below 1 just inside, above just outside.
        assert!(spectral_radius(&d.model, t, &d.k_d, margin - 0.01).unwrap() < 1.0);
        assert!(spectral_radius(&d.model, t, &d.k_d, margin + 0.01).unwrap() > 1.0);
        // The continuous model, the command half a period on either side of the margin.
        let periods = (20.0 / t) as usize;
        let inside = simulate(&d.model, t, &d.k_d, margin - 0.5, periods);
        let outside = simulate(&d.model, t, &d.k_d, margin + 0.5, periods);
        eprintln!(
            "  inside {inside} (radius {}), outside {outside} (radius {})",
            spectral_radius(&d.model, t, &d.k_d, margin - 0.5).unwrap(),
            spectral_radius(&d.model, t, &d.k_d, margin + 0.5).unwrap()
        );
        assert!(
            inside < 0.5,
            "{rate} Hz: {margin} - 0.5 periods did not settle: {inside}"
        );
        assert!(
            outside > 2.0,
            "{rate} Hz: {margin} + 0.5 periods did not diverge: {outside}"
        );
    }
}
