//! `wiprig-bench` (also `wiprig bench`): wiprig's performance figures, each measured next to its
//! baseline in the same invocation, with its target and whether it is met. Thresholds are reported, never enforced:
//! the command fails (exit 2) only when a measurement cannot be carried out at all.
//!
//! Sections (`--only NAME,...`): `lockstep` (real-time factor of the 60 s paper-b HFMC-on run),
//! `peer` (the Python peer in `bench/peer/`, with `--with-peer`), `realtime` (1 kHz and 10 kHz
//! on the pty link), `store` (persist and fetch one run), `writers` (two campaigns storing at
//! once: the single writer against a shared pool), `api` (readers against the series
//! endpoint while a real-time run proceeds), `sweep` (100 lockstep runs on 1 and 2 workers),
//! `fleet` (claim latency from the database's queue, and a sweep's throughput on 1, 2 and 3 rig
//! agents against one server's own workers), `search` (runs to the first falsification, CMA-ES
//! against random search, and an envelope's wall time on 2 workers against 1).

mod api;
mod fleet;
mod http;
mod lockstep;
mod peer;
mod pty_echo;
mod realtime;
mod report;
mod search;
mod store;
mod sweep;
mod writers;

pub use report::{Figure, Report, Target};

use std::sync::Arc;
use wiprig_rig::lockstep::RunResult;
use wiprig_rig::series::Series;
use wiprig_rig::sink::{CHUNK_SAMPLES, SeriesChunk};
use wiprig_rig::spec::CampaignSpec;
use wiprig_server::runner::record::{chunk_record, run_record};
use wiprig_server::store::{ChunkRecord, RunId, RunRecord, Store};

/// Every section, in the order they run.
pub const SECTIONS: [&str; 9] = [
    "lockstep", "peer", "realtime", "store", "writers", "api", "sweep", "fleet", "search",
];

/// What to measure and how long.
#[derive(Debug, Clone)]
pub struct Options {
    /// Shorter real-time runs and fewer repetitions (a smoke test).
    pub quick: bool,
    /// Run the Python peer (creating its virtualenv when missing).
    pub with_peer: bool,
    /// Sections to run; all when empty.
    pub only: Vec<String>,
    /// Progress lines on stderr.
    pub verbose: bool,
}

impl Options {
    fn wants(&self, section: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|s| s == section)
    }

    fn say(&self, msg: impl AsRef<str>) {
        if self.verbose {
            eprintln!("bench: {}", msg.as_ref());
        }
    }
}

/// The campaign every section starts from: `bench/peer/paper-b-hfmc-on.json` (paper-b's
/// HFMC-on scenario, 60 s, sensor noise off so the peer can reproduce it), embedded.
pub fn paper_b_hfmc_on() -> CampaignSpec {
    CampaignSpec::from_json(include_str!("../peer/paper-b-hfmc-on.json"))
        .expect("the embedded bench campaign is valid")
}

/// A run as the server stores it: its end's record and its series as chunks.
pub struct Recorded {
    pub record: RunRecord,
    pub chunks: Vec<Arc<ChunkRecord>>,
}

impl Recorded {
    pub fn of(result: &RunResult, series: &Series) -> anyhow::Result<Self> {
        let chunks = (0..series.len().div_ceil(CHUNK_SAMPLES))
            .map(|index| {
                let first_sample = index * CHUNK_SAMPLES;
                Arc::new(chunk_record(SeriesChunk {
                    index,
                    first_sample,
                    columns: series.copy_range(first_sample, CHUNK_SAMPLES),
                }))
            })
            .collect();
        Ok(Self {
            record: run_record(result)?,
            chunks,
        })
    }

    /// Stores the run as the runner does at its end: the chunks not yet stored (`from` on),
    /// in one transaction, then the end.
    pub async fn persist(&self, store: &Store, id: RunId, from: usize) -> anyhow::Result<()> {
        store
            .append_chunks(id, self.chunks[from.min(self.chunks.len())..].to_vec())
            .await?;
        store.finish_run(id, &self.record).await?;
        Ok(())
    }
}

/// Runs the selected sections; an unknown section name is an error.
pub fn run(opts: &Options) -> anyhow::Result<Report> {
    for name in &opts.only {
        if !SECTIONS.contains(&name.as_str()) {
            anyhow::bail!(
                "unknown bench section `{name}` (known: {})",
                SECTIONS.join(", ")
            );
        }
    }
    let mut report = Report::new(opts.quick);
    let mut ours = None;
    if opts.wants("lockstep") || (opts.wants("peer") && opts.with_peer) {
        opts.say("lockstep: paper-b HFMC-on, 60 s, in-process and wire links");
        let l = lockstep::measure(opts)?;
        if opts.wants("lockstep") {
            report.extend(l.figures());
        }
        ours = Some(l);
    }
    if opts.wants("peer") {
        if opts.with_peer {
            opts.say("peer: the Python peer in bench/peer/");
            let ours = ours.as_ref().expect("measured above");
            report.extend(peer::measure(opts, ours)?);
        } else if !opts.only.is_empty() {
            report.note("peer: skipped (give --with-peer to set up and run the Python peer)");
        }
    }
    if opts.wants("realtime") {
        opts.say("realtime: pty link at 1 kHz and 10 kHz");
        report.extend(realtime::measure(opts)?);
    }
    if opts.wants("store") {
        opts.say("store: persist and fetch one 60 s run");
        report.extend(store::measure(opts)?);
    }
    if opts.wants("writers") {
        opts.say("writers: two campaigns storing at once, one writer vs a shared pool");
        report.extend(writers::measure(opts)?);
    }
    if opts.wants("api") {
        opts.say("api: readers against the series endpoint while a 1 kHz run proceeds");
        report.extend(api::measure(opts)?);
    }
    if opts.wants("sweep") {
        opts.say("sweep: 100 lockstep runs on 1 and 2 workers");
        report.extend(sweep::measure(opts)?);
    }
    if opts.wants("fleet") {
        opts.say("fleet: claim latency, and a sweep on 1, 2 and 3 agents");
        report.extend(fleet::measure(opts)?);
    }
    if opts.wants("search") {
        opts.say("search: runs to falsification, cmaes against random; an envelope's wall time");
        report.extend(search::measure(opts)?);
    }
    Ok(report)
}

/// The median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The `q` quantile of sorted `v` (nearest rank; NaN when empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// A scratch path in the temp directory, unique to this process and `tag`.
fn scratch_path(tag: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("wiprig-bench-{}-{tag}.db", std::process::id()))
}

/// Removes a scratch SQLite file and its WAL companions.
fn remove_db(path: &std::path::Path) {
    for suffix in ["", "-wal", "-shm"] {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(p);
    }
}
