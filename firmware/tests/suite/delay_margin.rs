//! The loop's delay margin, from the delayed ZOH model's spectral radius, against a second
//! method: the continuous model integrated by RK4 with the firmware's filters run as its
//! recurrences and the command applied late. Just inside the margin the loop settles; just
//! outside it diverges. Both for the loop the firmware runs (its sensing filters in it) and
//! for the ideal full-state one.

use wiprig_firmware::design::delay::{LoopFilters, delay_margin, simulate, spectral_radius};
use wiprig_firmware::design::{DesignSpec, design};
use wiprig_firmware::reference::BuildOptions;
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
    let rho = spectral_radius(&d.model, d.discrete.t, &d.k_d, None, 0.0).unwrap();
    let slowest = d
        .discrete_closed_loop_poles
        .iter()
        .map(|p| p.abs)
        .fold(0.0, f64::max);
    assert!((rho - slowest).abs() < 1e-9, "{rho} vs {slowest}");
    assert!(rho < 1.0);
}

/// The filters of the firmware the rig runs.
fn firmware_filters() -> LoopFilters {
    LoopFilters::of(&BuildOptions::default().sensing)
}

#[test]
fn the_margin_is_the_boundary_a_simulation_finds_within_one_period() {
    let filters = firmware_filters();
    for rate in [1000.0, 500.0] {
        for with in [Some(&filters), None] {
            let d = reference(rate);
            let t = d.discrete.t;
            let m = delay_margin(&d.model, t, &d.k_d, with, 200.0).unwrap();
            let margin = m.periods.expect("a finite margin");
            let what = if with.is_some() {
                "firmware"
            } else {
                "full state"
            };
            eprintln!(
                "{rate} Hz, {what}: delay margin {margin:.3} periods ({:.2} ms)",
                margin * t * 1e3
            );
            assert!(margin > 1.0, "{rate} Hz: {margin}");
            let radius = |tau: f64| spectral_radius(&d.model, t, &d.k_d, with, tau).unwrap();
            // Spectral radius: below 1 just inside, above just outside.
            assert!(radius(margin - 0.01) < 1.0);
            assert!(radius(margin + 0.01) > 1.0);
            // The continuous model, the command half a period on either side of the margin.
            // The full-state loop's slow modes sit a hair inside the unit circle near its
            // margin, so it needs a long run to tell; the filtered loop's do not.
            let seconds = if with.is_some() { 4.0 } else { 20.0 };
            let periods = (seconds / t) as usize;
            let inside = simulate(&d.model, t, &d.k_d, with, margin - 0.5, periods);
            let outside = simulate(&d.model, t, &d.k_d, with, margin + 0.5, periods);
            eprintln!("  inside {inside}, outside {outside}");
            assert!(
                inside < 0.5,
                "{rate} Hz, {what}: {margin} - 0.5 periods did not settle: {inside}"
            );
            assert!(
                outside > 2.0,
                "{rate} Hz, {what}: {margin} + 0.5 periods did not diverge: {outside}"
            );
        }
    }
}

#[test]
fn the_firmware_filters_cost_most_of_the_full_state_margin() {
    let d = reference(1000.0);
    let t = d.discrete.t;
    let filtered = delay_margin(&d.model, t, &d.k_d, Some(&firmware_filters()), 200.0).unwrap();
    let full = delay_margin(&d.model, t, &d.k_d, None, 200.0).unwrap();
    let (filtered, full) = (filtered.periods.unwrap(), full.periods.unwrap());
    assert!(filtered < full / 4.0, "{filtered} vs {full}");
    // The wheel-rate filter's lag is what costs it: with a near-zero time constant (a bare
    // difference quotient, whose half-period lag still costs some) the margin is far larger.
    let fast = LoopFilters {
        rate_filter_tau_s: 1e-9,
        ..firmware_filters()
    };
    let fast = delay_margin(&d.model, t, &d.k_d, Some(&fast), 200.0).unwrap();
    assert!(fast.periods.unwrap() > 4.0 * filtered, "{fast:?}");
}
