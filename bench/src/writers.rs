//! The store's writer under two campaigns at once: each stores its runs as the queue does
//! (every full chunk while the run runs, then the run's end), both at the same time, while
//! readers at 1 request/s each (a dashboard's pace) fetch a stored run's series through the
//! API. Measured for the store's single writer connection and, in the same invocation, for
//! the layout before it (every query on one shared pool of four, transactions `BEGIN
//! DEFERRED`), whose chunk appends SQLite refused with "database is locked" when the other
//! campaign had committed between their read and their write.

use super::api::{PACE, READERS, Server, load};
use super::store::{SERIES_QUERY, new_run};
use super::{Figure, Options, Recorded, Target, median, quantile};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use wiprig_rig::sink::CHUNK_SAMPLES;
use wiprig_rig::spec::CampaignSpec;
use wiprig_server::store::{Store, StoreOptions};

/// What one layout gave: run-end times (ms), refused writes, API latencies (ms).
#[derive(Default)]
struct Outcome {
    persist_ms: Vec<f64>,
    refused: usize,
    writes: usize,
    api_ms: Vec<f64>,
}

impl Outcome {
    fn absorb(&mut self, other: Outcome) {
        self.persist_ms.extend(other.persist_ms);
        self.refused += other.refused;
        self.writes += other.writes;
        self.api_ms.extend(other.api_ms);
    }
}

/// One campaign of `runs` runs stored as the runner stores them; run-end times and refusals.
async fn campaign(
    store: Store,
    spec: CampaignSpec,
    run: Arc<Recorded>,
    runs: usize,
) -> anyhow::Result<(Vec<f64>, usize, usize)> {
    let (mut persist_ms, mut refused, mut writes) = (Vec::new(), 0, 0);
    let full = run
        .chunks
        .iter()
        .filter(|c| c.len() == CHUNK_SAMPLES)
        .count();
    for _ in 0..runs {
        let id = new_run(&store, &spec).await?;
        for chunk in &run.chunks[..full] {
            writes += 1;
            // The runner retries a refused chunk until it is stored: count it.
            if store.append_chunk(id, chunk.clone()).await.is_err() {
                refused += 1;
            }
        }
        let start = Instant::now();
        writes += 1;
        match run.persist(&store, id, full).await {
            Ok(()) => persist_ms.push(start.elapsed().as_secs_f64() * 1e3),
            Err(_) => refused += 1,
        }
    }
    Ok((persist_ms, refused, writes))
}

async fn measure_layout(
    options: StoreOptions,
    tag: &str,
    spec: &CampaignSpec,
    result: &Arc<Recorded>,
    runs: usize,
) -> anyhow::Result<Outcome> {
    let db = super::scratch_path(tag);
    super::remove_db(&db);
    let store = Store::open_with(&db.to_string_lossy(), options).await?;
    let read = new_run(&store, spec).await?;
    result.persist(&store, read, 0).await?;
    let server = Server::start(store.clone(), 2).await?;
    let done = Arc::new(AtomicBool::new(false));
    let path = format!("/api/runs/{read}/series?{SERIES_QUERY}");
    let readers = load(server.addr, path, Some(PACE), done.clone());
    let a = tokio::spawn(campaign(store.clone(), spec.clone(), result.clone(), runs));
    let b = tokio::spawn(campaign(store.clone(), spec.clone(), result.clone(), runs));
    let (a, b) = (a.await??, b.await??);
    done.store(true, Ordering::Relaxed);
    let api_ms =
        tokio::task::spawn_blocking(move || readers.join().expect("load thread")).await??;
    server.stop().await;
    store.close().await;
    super::remove_db(&db);
    Ok(Outcome {
        persist_ms: [a.0, b.0].concat(),
        refused: a.1 + b.1,
        writes: a.2 + b.2,
        api_ms,
    })
}

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let runs = if opts.quick { 4 } else { 24 };
    let mut spec = super::paper_b_hfmc_on();
    spec.link = wiprig_rig::link::LinkKind::Wire;
    let (_, result, series) = super::lockstep::time_run(&spec, &spec.link.clone())?;
    let result = Arc::new(Recorded::of(&result, &series)?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (single, pooled) = runtime.block_on(async {
        let pooled = StoreOptions {
            single_writer: false,
            ..StoreOptions::default()
        };
        // Twice each, alternating, so that neither layout gets the warmer page cache or the
        // quieter minute; the samples of both rounds are pooled.
        let mut single = Outcome::default();
        let mut shared = Outcome::default();
        for _ in 0..2 {
            let one = measure_layout(StoreOptions::default(), "writer", &spec, &result, runs);
            single.absorb(one.await?);
            let one = measure_layout(pooled.clone(), "pooled", &spec, &result, runs);
            shared.absorb(one.await?);
        }
        single.api_ms.sort_by(f64::total_cmp);
        shared.api_ms.sort_by(f64::total_cmp);
        anyhow::Ok((single, shared))
    })?;
    let note = |o: &Outcome| {
        format!(
            "{} of {} writes refused; run end max {:.1} ms; API p50 {:.2} ms over {} requests",
            o.refused,
            o.writes,
            o.persist_ms.iter().copied().fold(f64::NAN, f64::max),
            quantile(&o.api_ms, 0.5),
            o.api_ms.len()
        )
    };
    Ok(vec![
        Figure::new(
            4,
            "run end, two campaigns storing at once",
            median(single.persist_ms.clone()),
            "ms",
        )
        .vs_faster("shared pool, ms", median(pooled.persist_ms.clone()))
        .target(Target::AtMost(20.0))
        .note(format!(
            "{runs} 60 s runs per campaign, twice per layout alternating, 7 chunks each streamed \
             while it runs; one writer: {}; shared pool: {}",
            note(&single),
            note(&pooled)
        )),
        Figure::new(
            4,
            "writes refused, two campaigns storing at once",
            single.refused as f64,
            "",
        )
        .vs("shared pool", pooled.refused as f64)
        .target(Target::AtMost(0.0)),
        Figure::new(
            5,
            format!("API p99 while two campaigns store, {READERS} readers at 1 req/s"),
            quantile(&single.api_ms, 0.99),
            "ms",
        )
        .vs("shared pool, ms", quantile(&pooled.api_ms, 0.99))
        .target(Target::AtMost(10.0)),
    ])
}
