//! Lockstep results are a contract: every preset's series and metrics, and a seeded Monte Carlo
//! sweep's, on every link, against digests recorded from the rig as it was. A refactoring of
//! the engine must leave every bit where it was; a deliberate change of the model or the
//! firmware records new digests, saying why in its commit.

use wiprig_server::rig::campaign::run_all;
use wiprig_server::rig::link::LinkKind;
use wiprig_server::rig::link::SerialDevices;
use wiprig_server::rig::plan::{Limits, Plan};
use wiprig_server::rig::presets;
use wiprig_server::rig::series::CHANNELS;
use wiprig_server::rig::sink::SeriesCollector;
use wiprig_server::rig::spec::CampaignSpec;

/// FNV-1a, 64 bits.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }

    fn bytes(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x100_0000_01b3);
        }
    }
}

/// One digest over every run of `spec`: each run's label, every sample of every channel (bit
/// patterns), and its metrics and criteria as JSON.
fn campaign_digest(spec: &CampaignSpec) -> u64 {
    let mut h = Fnv::new();
    let plan = Plan::build(spec.clone(), &Limits::default()).unwrap();
    let finished = run_all(
        &plan,
        2,
        &SerialDevices::Paths,
        |_| SeriesCollector::default(),
        |_, _, _, _| {},
    );
    for f in finished {
        let run = &plan.runs[f.run];
        let r = f.result.unwrap_or_else(|e| panic!("{}: {e}", run.label));
        let series = f.sink.series();
        h.bytes(run.label.as_bytes());
        for channel in CHANNELS {
            for v in series.channel(channel).unwrap() {
                h.bytes(&v.to_bits().to_le_bytes());
            }
        }
        h.bytes(without_robustness(&serde_json::to_string(&r.metrics).unwrap()).as_bytes());
        h.bytes(without_robustness(&serde_json::to_string(&r.criteria).unwrap()).as_bytes());
    }
    h.0
}

/// `json` without its `"robustness":NUMBER` members: the margins came after these digests were
/// recorded, and are derived from what the digests hold (they are tested on their own).
fn without_robustness(json: &str) -> String {
    let mut out = String::with_capacity(json.len());
    let mut rest = json;
    while let Some(at) = rest.find("\"robustness\":") {
        let (before, after) = rest.split_at(at);
        // The member and the comma that joined it to the previous one.
        out.push_str(before.strip_suffix(',').unwrap_or(before));
        let end = after.find([',', '}']).unwrap_or(after.len());
        rest = &after[end..];
        if before.ends_with('{') {
            rest = rest.strip_prefix(',').unwrap_or(rest);
        }
    }
    out.push_str(rest);
    out
}

#[test]
fn the_digest_leaves_out_the_margins_and_only_them() {
    assert_eq!(
        without_robustness(r#"[{"a":1,"robustness":-0.25,"b":2},{"robustness":1e-3,"c":3}]"#),
        r#"[{"a":1,"b":2},{"c":3}]"#
    );
    assert_eq!(
        without_robustness(r#"{"x":1,"robustness":0.5}"#),
        r#"{"x":1}"#
    );
}

fn on(mut spec: CampaignSpec, link: LinkKind) -> CampaignSpec {
    spec.link = link;
    spec
}

/// A seeded Monte Carlo sweep of paper-b's push: scale and upper weight drawn.
fn monte_carlo() -> CampaignSpec {
    CampaignSpec::from_json(
        r#"{"name": "mc", "seed": 11,
            "scenarios": [{"name": "push", "duration_s": 4,
              "disturbance": {"segments": [{"type": "half_sine", "start_s": 0.5, "duration_s": 1, "peak_n": 40}]}}],
            "sweep": {"monte_carlo": {"runs": 6, "seed": 5,
              "ranges": {"push_scale": [0.5, 1.2], "upper_weight_kg": [0, 3]}}}}"#,
    )
    .unwrap()
}

/// (what, digest). Recorded before the engine's redesign, and again when the estimate lag
/// (`fd_estimate_lag_s`) became the delay between the true force's and the estimate's
/// crossings of 90 % of the change's peak: with that one metric left out, the digests of the
/// code before and after that change were equal (every sample and every other metric the same).
/// The links agree with each other bit for bit, as they must: the same DUT session behind every
/// transport.
const RECORDED: [(&str, u64); 9] = [
    ("paper-a in-process", 0xbd7783d485f74ca7),
    ("paper-a wire", 0xbd7783d485f74ca7),
    ("paper-b in-process", 0xaad30b344387fe07),
    ("paper-b wire", 0xaad30b344387fe07),
    ("paper-b pty", 0xaad30b344387fe07),
    ("firmware-compare pty", 0x069a44524cb91235),
    ("monte-carlo in-process", 0x8e5336e0881aaac2),
    ("monte-carlo wire", 0x8e5336e0881aaac2),
    ("monte-carlo pty", 0x8e5336e0881aaac2),
];

fn spec_of(what: &str) -> CampaignSpec {
    let (name, link) = what.split_once(' ').unwrap();
    let link: LinkKind = link.parse().unwrap();
    let spec = match name {
        "monte-carlo" => monte_carlo(),
        preset => presets::preset(preset).unwrap(),
    };
    on(spec, link)
}

#[test]
fn lockstep_results_on_every_link_are_bit_for_bit_the_recorded_ones() {
    let got: Vec<(&str, u64)> = RECORDED
        .iter()
        .map(|(what, _)| (*what, campaign_digest(&spec_of(what))))
        .collect();
    let table: String = got
        .iter()
        .map(|(w, d)| format!("    (\"{w}\", {d:#018x}),\n"))
        .collect();
    assert_eq!(got, RECORDED, "digests now:\n{table}");
}
