//! An emulated line in lockstep, against the closed form: a reply is first applied in the
//! period its last octet comes in during, `floor((octets out + octets back) x 10 / baud +
//! compute) / T` periods after its sensor frame, at several baud rates, rates and compute
//! times; the delay a run reports is the same figure; two runs give identical series.
//!
//! Which reply the rig held at each step is read from the recorded `phi_ref` channel: a link
//! wrapped around the in-process firmware writes each reply's sequence number into its
//! `phi_ref_urad` telemetry, which the plant never reads.

use std::sync::{Arc, Mutex};
use std::time::Duration;
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_plant_emulator::Params;
use wiprig_protocol::{ActuatorFrame, Frame, Message, SensorFrame, UART_BITS_PER_BYTE};
use wiprig_rig::link::{InProcessLink, Link, LinkError};
use wiprig_rig::series::Series;
use wiprig_rig::sink::SeriesCollector;
use wiprig_rig::spec::CampaignSpec;

/// The in-process firmware, each reply stamped with its sequence number; the sequence
/// numbers of the sensor frames sent, in order.
struct Stamped {
    inner: InProcessLink,
    sensor_seqs: Arc<Mutex<Vec<u32>>>,
}

impl Link for Stamped {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        if matches!(frame.message, Message::SensorFrame(_)) {
            self.sensor_seqs.lock().unwrap().push(frame.seq);
        }
        self.inner.send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        Ok(self.inner.recv(timeout)?.map(|mut f| {
            if let Message::ActuatorFrame(a) = &mut f.message {
                a.phi_ref_urad = f.seq as i32;
            }
            f
        }))
    }
    fn set_time_us(&mut self, now_us: u64) {
        self.inner.set_time_us(now_us);
    }
}

fn spec(rate_hz: u32, line: Option<(u32, f64)>) -> CampaignSpec {
    let line = line.map_or(String::new(), |(baud, compute)| {
        format!(r#""line": {{"baud": {baud}, "dut_compute_us": {compute}}},"#)
    });
    let text = format!(
        r#"{{"name": "line", "link": "in-process", "seed": 3,
             "timing": {{"rate_hz": {rate_hz}}},
             "controller": {{"hfmc": true}}, {line}
             "scenarios": [{{"name": "push", "duration_s": 0.6,
               "disturbance": {{"segments": [{{"type": "half_sine", "start_s": 0.1, "duration_s": 0.3, "peak_n": 20.0}}]}}}}]}}"#
    );
    let spec = CampaignSpec::parse(&text).expect("spec parses");
    spec.validate().expect("spec is valid");
    spec
}

struct Ran {
    series: Series,
    sensor_seqs: Vec<u32>,
    result: wiprig_rig::result::RunResult,
}

fn run(spec: &CampaignSpec) -> Ran {
    let session = reference::session(&Params::reference(), &BuildOptions::default()).unwrap();
    let seqs = Arc::new(Mutex::new(Vec::new()));
    let mut link = Stamped {
        inner: InProcessLink::new(session),
        sensor_seqs: seqs.clone(),
    };
    let mut sink = SeriesCollector::default();
    let result = wiprig_rig::lockstep::run(spec, 0, &mut link, &mut sink).expect("run");
    assert_eq!(result.end.status(), "completed");
    let sensor_seqs = seqs.lock().unwrap().clone();
    Ran {
        series: sink.series(),
        sensor_seqs,
        result,
    }
}

/// Per step: how many periods before it the frame whose reply it held was sent (`None` while
/// it held no reply yet).
fn lags(ran: &Ran) -> Vec<Option<i64>> {
    let held = ran.series.channel("phi_ref").unwrap();
    // Every step sent one sensor frame; the frames before them went out during the start.
    let first = ran.sensor_seqs.len() - held.len();
    let step_seqs = &ran.sensor_seqs[first..];
    held.iter()
        .zip(step_seqs)
        .map(|(&h, &sent)| {
            let h = (h * 1e6).round() as i64;
            (h != 0).then(|| i64::from(sent) - h)
        })
        .collect()
}

/// The closed form: the sensor frame and the reply back to back on the line, plus compute.
fn closed_form_delay_s(baud: u32, compute_us: f64) -> f64 {
    let octets = SensorFrame::WIRE_LEN + ActuatorFrame::WIRE_LEN;
    (octets as f64) * f64::from(UART_BITS_PER_BYTE) / f64::from(baud) + compute_us * 1e-6
}

#[test]
fn each_reply_is_first_applied_in_the_period_its_arrival_falls_in() {
    let cases = [
        // (rate, baud, compute): delays of 0.06 to 2.5 periods.
        (1000, 446_429, 150.0),
        (1000, 460_800, 900.0),
        (250, 115_200, 0.0),
        (2000, 921_600, 200.0),
        (500, 230_400, 2500.0),
        (10_000, 3_000_000, 0.0),
        (1000, 10_000_000, 0.0),
    ];
    for (rate_hz, baud, compute_us) in cases {
        let ran = run(&spec(rate_hz, Some((baud, compute_us))));
        let delay_s = closed_form_delay_s(baud, compute_us);
        let periods = delay_s * f64::from(rate_hz);
        let expected = periods.floor() as i64;
        let lags = lags(&ran);
        let held: Vec<i64> = lags.iter().flatten().copied().collect();
        assert!(
            held.len() + 2 >= lags.len() - expected as usize,
            "{baud} baud at {rate_hz} Hz: {} of {} steps held a reply",
            held.len(),
            lags.len()
        );
        assert!(
            held.iter().all(|&l| l == expected),
            "{baud} baud at {rate_hz} Hz, {compute_us} us: delay {periods:.3} periods, \
             expected every reply applied {expected} periods after its frame, got {:?}",
            held.iter()
                .filter(|&&l| l != expected)
                .take(5)
                .collect::<Vec<_>>()
        );
        // The report says the same: the transport delay in periods, and the applied one.
        let line = ran.result.timing.line.as_ref().expect("a line report");
        assert!(
            (line.transport_delay_mean_periods - periods).abs() < 1e-9
                && (line.transport_delay_max_periods - periods).abs() < 1e-9,
            "{line:?} vs {periods}"
        );
        assert_eq!(line.applied_delay_max_periods, Some(expected as f64));
        assert_eq!(
            ran.result.timing.get("loop_delay_mean_periods"),
            Some(line.transport_delay_mean_periods)
        );
    }
}

#[test]
fn without_a_line_each_reply_is_applied_to_its_own_period() {
    let ran = run(&spec(1000, None));
    let lags = lags(&ran);
    assert!(lags.iter().flatten().all(|&l| l == 0));
    assert!(ran.result.timing.line.is_none());
    assert_eq!(ran.result.timing.get("loop_delay_mean_periods"), None);
}

#[test]
fn two_runs_with_a_line_give_identical_series_and_the_line_changes_them() {
    let with = spec(1000, Some((446_429, 150.0)));
    let (a, b) = (run(&with), run(&with));
    let bits = |s: &Series| -> Vec<Vec<u64>> {
        s.columns()
            .iter()
            .map(|c| c.iter().map(|v| v.to_bits()).collect())
            .collect()
    };
    assert_eq!(bits(&a.series), bits(&b.series));
    let direct = run(&spec(1000, None));
    assert_ne!(
        bits(&a.series)[1],
        bits(&direct.series)[1],
        "the delay moves phi"
    );
}

#[test]
fn a_line_too_slow_for_the_rate_is_refused_naming_its_baud() {
    let text =
        r#"{"name": "x", "line": {"baud": 115200}, "scenarios": [{"name": "s", "duration_s": 1}]}"#;
    let e = CampaignSpec::parse(text).unwrap().validate().unwrap_err();
    assert_eq!(e.field, "line.baud");
    assert!(e.reason.contains("115200 baud cannot carry 1000 Hz"), "{e}");
    let text = r#"{"name": "x", "link": "serial:/dev/null@460800", "scenarios": [{"name": "s", "duration_s": 1, "line": {"baud": 460800}}]}"#;
    let e = CampaignSpec::parse(text).unwrap().validate().unwrap_err();
    assert_eq!(e.field, "scenarios[0].line");
    let text = r#"{"name": "x", "link": "wire", "timing": {"mode": "realtime"}, "line": {"baud": 460800}, "scenarios": [{"name": "s", "duration_s": 1}]}"#;
    let e = CampaignSpec::parse(text).unwrap().validate().unwrap_err();
    assert_eq!(e.field, "line");
    assert!(e.reason.contains("pty"), "{e}");
    let text = r#"{"name": "x", "line": {"baud": 460800, "dut_compute_us": -1}, "scenarios": [{"name": "s", "duration_s": 1}]}"#;
    let e = CampaignSpec::parse(text).unwrap().validate().unwrap_err();
    assert_eq!(e.field, "line.dut_compute_us");
    let text = r#"{"name": "x", "line": {"baud": 460800, "bits": 9}, "scenarios": [{"name": "s", "duration_s": 1}]}"#;
    let e = CampaignSpec::parse(text).unwrap_err();
    assert!(e.to_string().contains("bits"), "{e}");
}

/// The margin `wiprig design` reports against the rig itself (the nonlinear plant, the
/// firmware with its quantized sensors): with the line making each command land a whole
/// number of periods late, the largest whole delay inside the margin settles and the next one
/// outside it does not (the loop's oscillation grows until the battery voltage bounds it).
#[test]
fn the_design_margin_predicts_where_the_rig_loses_the_loop_within_one_period() {
    use wiprig_firmware::design::delay::{LoopFilters, delay_margin};
    use wiprig_firmware::design::{DesignSpec, design};
    for rate_hz in [1000u32, 500] {
        let d = design(
            &Params::reference(),
            &DesignSpec {
                rate_hz: f64::from(rate_hz),
                ..DesignSpec::default()
            },
        )
        .unwrap();
        let filters = LoopFilters::of(&BuildOptions::default().sensing);
        let margin = delay_margin(&d.model, d.discrete.t, &d.k_d, Some(&filters), 200.0)
            .unwrap()
            .periods
            .unwrap();
        let inside = margin.floor() as u32;
        let (settled, outside_run) = (still_run(rate_hz, inside), still_run(rate_hz, inside + 1));
        eprintln!(
            "{rate_hz} Hz: margin {margin:.2} periods; {inside} late: {settled:?}; {} late: {outside_run:?}",
            inside + 1
        );
        assert!(
            settled.tilt_end < 0.1 * settled.tilt_start && settled.saturated_share < 0.01,
            "{rate_hz} Hz, {inside} periods late (inside {margin:.2}) did not settle: {settled:?}"
        );
        assert!(
            outside_run.saturated_share > 0.2,
            "{rate_hz} Hz, {} periods late (outside {margin:.2}) did not lose the loop: {outside_run:?}",
            inside + 1
        );
    }
}

#[derive(Debug)]
struct Still {
    tilt_start: f64,
    /// The largest |theta| over the last quarter of the run.
    tilt_end: f64,
    /// The share of the last quarter's samples at the battery voltage.
    saturated_share: f64,
}

/// 8 s from a 0.02 rad lean, no push, HFMC off, over a line at 446429 baud whose DUT compute
/// puts every reply `late` whole periods after its frame (half a period into that one).
fn still_run(rate_hz: u32, late: u32) -> Still {
    let period_s = 1.0 / f64::from(rate_hz);
    let serialization_s = closed_form_delay_s(446_429, 0.0);
    let compute_us = ((f64::from(late) + 0.5) * period_s - serialization_s) * 1e6;
    assert!(
        compute_us >= 0.0,
        "{late} periods is less than the line alone"
    );
    let text = format!(
        r#"{{"name": "still", "link": "in-process", "seed": 1, "timing": {{"rate_hz": {rate_hz}}},
             "controller": {{"hfmc": false}},
             "line": {{"baud": 446429, "dut_compute_us": {compute_us}}},
             "scenarios": [{{"name": "still", "duration_s": 8.0, "x0": [0, 0, 0.02, 0]}}]}}"#
    );
    let spec = CampaignSpec::parse(&text).unwrap();
    let ran = run(&spec);
    assert_eq!(
        ran.result
            .timing
            .line
            .as_ref()
            .unwrap()
            .applied_delay_max_periods,
        Some(f64::from(late))
    );
    let theta = ran.series.channel("theta").unwrap();
    let volts = ran.series.channel("voltage").unwrap();
    let tail = theta.len() * 3 / 4;
    let v_max = Params::reference().V_max;
    Still {
        tilt_start: theta[0].abs(),
        tilt_end: theta[tail..].iter().fold(0.0, |m, v| m.max(v.abs())),
        saturated_share: volts[tail..]
            .iter()
            .filter(|v| v.abs() >= 0.999 * v_max)
            .count() as f64
            / (volts.len() - tail) as f64,
    }
}
