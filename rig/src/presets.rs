//! Built-in campaigns reproducing the paper's experiments (DESIGN.md, "Built-in presets").

use super::spec::CampaignSpec;

/// Names and one-line descriptions of the presets.
pub const PRESETS: [(&str, &str); 4] = [
    (
        "paper-a",
        "static force staircase: 0.5 kg weights every 6.5 s at d, HFMC off (paper Figs. 8-9)",
    ),
    (
        "paper-b",
        "a 50 N, 1 s human push at d, HFMC off vs on (paper Fig. 10)",
    ),
    (
        "firmware-compare",
        "paper-b's HFMC-on push against the Rust and the fixed-point C firmware, both processes on the pty link",
    ),
    (
        "paper-b-uart",
        "paper-b's HFMC-on push with the loop direct and over a UART at 446429 baud (the F2808's), so compare shows what the line's delay costs",
    ),
];

/// The preset's campaign spec as JSON text (what `wiprig run paper-b` runs).
pub fn preset_json(name: &str) -> Option<&'static str> {
    match name {
        "paper-a" => Some(PAPER_A),
        "paper-b" => Some(PAPER_B),
        "firmware-compare" => Some(FIRMWARE_COMPARE),
        "paper-b-uart" => Some(PAPER_B_UART),
        _ => None,
    }
}

/// The parsed preset (validated where it runs: by the planner, like any spec).
pub fn preset(name: &str) -> Option<CampaignSpec> {
    // The presets are part of the build: a preset that does not parse or plan is a bug caught
    // by tests.
    preset_json(name).map(|text| CampaignSpec::parse(text).expect("built-in preset parses"))
}

/// Six weights (the 20 deg bound holds up to about 6.8): each adds 4.905 N at d, about 3.04 deg
/// of lean and 3.43 N m of torque. The per-step estimate must be within 10 % of the true torque.
const PAPER_A: &str = r#"{
  "name": "paper-a",
  "description": "Static force staircase (paper Exp. A): 0.5 kg weights hung at d every 6.5 s, HFMC off; per-step true vs estimated torque.",
  "seed": 1,
  "controller": {"hfmc": false},
  "scenarios": [{
    "name": "staircase",
    "duration_s": 43.0,
    "disturbance": {"segments": [
      {"type": "staircase", "start_s": 2.0, "mass_per_step_kg": 0.5, "interval_s": 6.5, "count": 6}
    ]},
    "criteria": [
      {"metric": "tilt_bound_held", "op": "==", "limit": 1},
      {"metric": "step_td_error_max_rel", "op": "<=", "limit": 0.1}
    ]
  }]
}"#;

/// Without HFMC the push tips the robot past 20 deg; with it the robot yields about -10 rad of
/// wheel travel and stays near 0.3 rad.
const PAPER_B: &str = r#"{
  "name": "paper-b",
  "description": "Human push at the upper part (paper Exp. B): 50 N, 1 s half-sine at d; HFMC off exceeds the 20 deg bound, HFMC on yields.",
  "seed": 2,
  "controller": {"h": -0.4, "dead_zone_n": [5.0, 15.0]},
  "scenarios": [
    {
      "name": "hfmc-off",
      "duration_s": 10.0,
      "controller": {"hfmc": false},
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [{"metric": "tilt_bound_held", "op": "==", "limit": 0}]
    },
    {
      "name": "hfmc-on",
      "duration_s": 60.0,
      "controller": {"hfmc": true},
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_rad", "op": "<=", "limit": 0.35},
        {"metric": "final_phi_rad", "op": "<=", "limit": -5.0},
        {"metric": "final_phi_rad", "op": ">=", "limit": -15.0}
      ]
    }
  ]
}"#;

/// The same push against both firmware builds, each a process on a pseudo-terminal as the
/// TMS320 sits on its UART: same verdicts expected; the estimation statistics differ by what
/// fixed-point quantization costs. Needs `make -C firmware/c` (or `$WIPRIG_FIRMWARE_C`).
const FIRMWARE_COMPARE: &str = r#"{
  "name": "firmware-compare",
  "description": "paper-b's HFMC-on push (50 N, 1 s half-sine at d) against the float Rust firmware and the fixed-point C firmware, both over the pty link.",
  "seed": 2,
  "link": "pty",
  "controller": {"hfmc": true, "h": -0.4, "dead_zone_n": [5.0, 15.0]},
  "scenarios": [
    {
      "name": "rust",
      "firmware": "rust",
      "duration_s": 60.0,
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_rad", "op": "<=", "limit": 0.35},
        {"metric": "final_phi_rad", "op": "<=", "limit": -5.0},
        {"metric": "final_phi_rad", "op": ">=", "limit": -15.0}
      ]
    },
    {
      "name": "c",
      "firmware": "c",
      "duration_s": 60.0,
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_rad", "op": "<=", "limit": 0.35},
        {"metric": "final_phi_rad", "op": "<=", "limit": -5.0},
        {"metric": "final_phi_rad", "op": ">=", "limit": -15.0}
      ]
    }
  ]
}"#;

/// paper-b's HFMC-on push twice: with the rig's loop as direct as the DSP's own sensors, and
/// over the UART a board sits on, at the 446429 baud a 100 MHz F2808 makes (100 MHz / 14 /
/// 16), with 150 us for the DSP's control step. The line makes the round trip 1.4 periods at
/// 1 kHz; the loop's delay margin (`wiprig design`) is far above that, so both hold and the
/// compare shows the cost in tilt, estimate error and travel.
const PAPER_B_UART: &str = r#"{
  "name": "paper-b-uart",
  "description": "paper-b's HFMC-on push (50 N, 1 s half-sine at d), direct and over a 446429-baud UART with 150 us of DSP compute: what the line's delay costs.",
  "seed": 2,
  "controller": {"hfmc": true, "h": -0.4, "dead_zone_n": [5.0, 15.0]},
  "scenarios": [
    {
      "name": "direct",
      "duration_s": 60.0,
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_rad", "op": "<=", "limit": 0.35},
        {"metric": "final_phi_rad", "op": "<=", "limit": -5.0},
        {"metric": "final_phi_rad", "op": ">=", "limit": -15.0}
      ]
    },
    {
      "name": "uart-446429",
      "duration_s": 60.0,
      "line": {"baud": 446429, "dut_compute_us": 150},
      "disturbance": {"segments": [{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50.0}]},
      "criteria": [
        {"metric": "tilt_bound_held", "op": "==", "limit": 1},
        {"metric": "max_tilt_rad", "op": "<=", "limit": 0.35},
        {"metric": "final_phi_rad", "op": "<=", "limit": -5.0},
        {"metric": "final_phi_rad", "op": ">=", "limit": -15.0}
      ]
    }
  ]
}"#;

#[cfg(test)]
mod tests {
    use crate::plan::{Limits, Plan};

    #[test]
    fn every_preset_parses_and_plans() {
        for (name, _) in super::PRESETS {
            let spec = super::preset(name).unwrap();
            assert_eq!(spec.name, name);
            let plan = Plan::build(spec, &Limits::default()).unwrap();
            assert!(!plan.runs.is_empty());
        }
    }

    #[test]
    fn firmware_compare_names_both_builds_on_the_pty_link() {
        let spec = super::preset("firmware-compare").unwrap();
        assert_eq!(spec.firmware_of(0), "rust");
        assert_eq!(spec.firmware_of(1), "c");
        assert_eq!(spec.link, crate::link::LinkKind::Pty);
    }
}
