//! Item 4: the store. Persist one 60 s full-rate run (12 channels: every chunk, then the run's
//! end, as the runner does when none went in during the run), fetch a
//! 2000-point 6-channel decimated series through the API (`GET /api/runs/{id}/series`), bytes
//! per run. The baseline is the codec the store used before the zstd layout (raw, deflate and
//! xor+shuffle+deflate all tried, the smallest kept, one channel after the other), measured on the
//! same series: its encode plus the same inserts, its bytes, and the same fetch of a run whose
//! chunks were stored that way.

use super::{Figure, Options, Recorded, Target, median};
use anyhow::Context;
use flate2::Compression;
use flate2::write::DeflateEncoder;
use std::io::Write;
use std::time::Instant;
use wiprig_rig::series::{CHANNELS, Series};
use wiprig_rig::sink::CHUNK_SAMPLES;
use wiprig_rig::spec::CampaignSpec;
use wiprig_server::store::{NewCampaign, NewRun, RunId, RunRoute, Store};

/// The fetch item 4 times (and item 5 loads): 6 channels, 2000 points each.
pub const SERIES_QUERY: &str =
    "channels=phi,theta,theta_hat,fd_true,fd_hat,voltage&max_points=2000";

fn deflate(bytes: &[u8]) -> Vec<u8> {
    let mut enc = DeflateEncoder::new(Vec::with_capacity(bytes.len() / 2), Compression::fast());
    enc.write_all(bytes).expect("writing to a Vec cannot fail");
    enc.finish().expect("writing to a Vec cannot fail")
}

/// The pre-issue-8 chunk encoder, kept here as the baseline.
fn legacy_encode(values: &[f64]) -> (&'static str, Vec<u8>) {
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let n = values.len();
    let mut shuffled = vec![0u8; n * 8];
    let mut prev = 0u64;
    for (k, v) in values.iter().enumerate() {
        let bits = v.to_bits();
        for (b, byte) in (bits ^ prev).to_le_bytes().into_iter().enumerate() {
            shuffled[b * n + k] = byte;
        }
        prev = bits;
    }
    let xor = deflate(&shuffled);
    let plain = deflate(&raw);
    if xor.len() <= plain.len() && xor.len() < raw.len() {
        (wiprig_server::store::XOR_SHUFFLE_DEFLATE, xor)
    } else if plain.len() < raw.len() {
        (wiprig_server::store::DEFLATE, plain)
    } else {
        (wiprig_server::store::RAW, raw)
    }
}

/// Stores a fresh campaign with one run of `spec`, marked running; its id.
pub async fn new_run(store: &Store, spec: &CampaignSpec) -> anyhow::Result<RunId> {
    let document = serde_json::to_value(spec)?;
    let campaign = store
        .create_campaign(&NewCampaign {
            name: &spec.name,
            seed: spec.seed,
            preset: None,
            spec: &document,
        })
        .await?;
    let link = spec.link.to_string();
    let run = store
        .create_run(NewRun {
            route: RunRoute::any_lockstep(),
            campaign_id: campaign,
            ordinal: 0,
            label: &spec.scenarios[0].name,
            sweep_values: &[],
            run_spec: &document,
            seed: spec.seed,
            link: &link,
        })
        .await?;
    store.mark_run_running(run).await?;
    Ok(run)
}

/// Replaces run `id`'s chunks with the legacy encoding of `series`, in one transaction; the
/// wall time of encode plus inserts and the bytes.
async fn store_legacy(store: &Store, id: RunId, series: &Series) -> anyhow::Result<(f64, u64)> {
    let start = Instant::now();
    let chunk = CHUNK_SAMPLES;
    let t = series.channel("t").context("no t")?;
    let mut rows = Vec::new();
    for channel in CHANNELS {
        let col = series.channel(channel).context("channel")?;
        for (index, values) in col.chunks(chunk).enumerate() {
            let (encoding, data) = legacy_encode(values);
            let first = index * chunk;
            rows.push((channel, index, first, values.len(), encoding, data));
        }
    }
    let pool = store
        .sqlite_pool()
        .context("the old codec's baseline is measured on SQLite")?;
    let mut tx = pool.begin().await?;
    sqlx::query("DELETE FROM series_chunks WHERE run_id = ?1")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    let mut bytes = 0u64;
    for (channel, index, first, n, encoding, data) in rows {
        bytes += data.len() as u64;
        sqlx::query(
            "INSERT INTO series_chunks (run_id, channel, chunk_index, first_sample, n_samples, \
               t_first, t_last, encoding, data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        )
        .bind(id)
        .bind(channel)
        .bind(index as i64)
        .bind(first as i64)
        .bind(n as i64)
        .bind(t[first])
        .bind(t[first + n - 1])
        .bind(encoding)
        .bind(data)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    Ok((start.elapsed().as_secs_f64(), bytes))
}

/// Wall time (ms) of one fetch of `path` on a fresh connection.
async fn time_once(addr: std::net::SocketAddr, path: &str) -> anyhow::Result<f64> {
    let mut conn = super::http::Conn::open(addr).await?;
    let start = Instant::now();
    let r = conn.get(path).await?;
    anyhow::ensure!(r.status == 200, "GET {path}: {}", r.status);
    Ok(start.elapsed().as_secs_f64() * 1e3)
}

/// Median wall time (ms) of `reps` fetches of `path`.
async fn time_fetch(addr: std::net::SocketAddr, path: &str, reps: usize) -> anyhow::Result<f64> {
    let mut conn = super::http::Conn::open(addr).await?;
    let mut ms = Vec::with_capacity(reps);
    for _ in 0..=reps {
        let start = Instant::now();
        let r = conn.get(path).await?;
        anyhow::ensure!(r.status == 200, "GET {path}: {}", r.status);
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.remove(0); // the first warms the page cache and the pool
    Ok(median(ms))
}

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let mut spec = super::paper_b_hfmc_on();
    spec.link = wiprig_rig::link::LinkKind::Wire;
    let (_, result, series) = super::lockstep::time_run(&spec, &spec.link.clone())?;
    let recorded = Recorded::of(&result, &series)?;
    let reps = if opts.quick { 3 } else { 9 };
    let path = super::scratch_path("store");
    super::remove_db(&path);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let out = runtime.block_on(async {
        let store = Store::open(&path.to_string_lossy()).await?;
        let mut persist_ms = Vec::with_capacity(reps);
        let mut checkpoint_ms = Vec::with_capacity(reps);
        let mut last = None;
        for _ in 0..reps {
            let id = new_run(&store, &spec).await?;
            let start = Instant::now();
            recorded.persist(&store, id, 0).await?;
            persist_ms.push(start.elapsed().as_secs_f64() * 1e3);
            // The WAL checkpoint that follows runs in the background, off the run-end path;
            // its time is reported beside, and each persist starts from a settled WAL.
            let start = Instant::now();
            store.wait_for_checkpoint().await;
            checkpoint_ms.push(start.elapsed().as_secs_f64() * 1e3);
            last = Some(id);
        }
        let id = last.expect("reps > 0");
        let bytes = store.series_bytes(id).await?;
        // What the server does: the runner stores each full chunk while the run runs, so the
        // run's end only writes the last, partial chunk and the summary rows.
        let mut streamed_ms = Vec::with_capacity(reps);
        let full = series.len() / CHUNK_SAMPLES;
        for _ in 0..reps {
            let sid = new_run(&store, &spec).await?;
            for chunk in &recorded.chunks[..full] {
                store.append_chunk(sid, chunk.clone()).await?;
            }
            let start = Instant::now();
            recorded.persist(&store, sid, full).await?;
            streamed_ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
        let legacy_id = new_run(&store, &spec).await?;
        recorded.persist(&store, legacy_id, 0).await?;
        let mut legacy_ms = Vec::with_capacity(reps);
        let mut legacy_bytes = 0;
        for _ in 0..reps.min(3) {
            let (s, b) = store_legacy(&store, legacy_id, &series).await?;
            legacy_ms.push(s * 1e3);
            legacy_bytes = b;
        }
        let server = super::api::Server::start(store.clone(), 2).await?;
        let fetch = |id: RunId| format!("/api/runs/{id}/series?{SERIES_QUERY}");
        // Cold: each window asked for the first time (decoded and decimated); warm: the same
        // window again (the server caches finished runs' decimated series).
        let mut cold_ms = Vec::with_capacity(reps);
        for k in 0..reps {
            let window = format!("{}&from={}", fetch(id), 0.001 * k as f64);
            cold_ms.push(time_once(server.addr, &window).await?);
        }
        let fetch_ms = median(cold_ms);
        let warm_ms = time_fetch(server.addr, &fetch(id), reps * 3).await?;
        let mut legacy_cold = Vec::with_capacity(reps);
        for k in 0..reps {
            let window = format!("{}&from={}", fetch(legacy_id), 0.001 * k as f64);
            legacy_cold.push(time_once(server.addr, &window).await?);
        }
        let legacy_fetch_ms = median(legacy_cold);
        server.stop().await;
        store.close().await;
        anyhow::Ok((
            (
                median(persist_ms),
                median(streamed_ms),
                median(checkpoint_ms),
            ),
            bytes,
            median(legacy_ms),
            legacy_bytes,
            (fetch_ms, warm_ms),
            legacy_fetch_ms,
        ))
    });
    super::remove_db(&path);
    let (
        (persist_ms, streamed_ms, checkpoint_ms),
        bytes,
        legacy_ms,
        legacy_bytes,
        (fetch_ms, warm_ms),
        legacy_fetch_ms,
    ) = out?;
    let mb = |b: u64| b as f64 / 1e6;
    let samples = series.len();
    Ok(vec![
        Figure::new(4, "persist one 60 s run (12 channels)", persist_ms, "ms")
            .vs_faster("old codec: encode + inserts, ms", legacy_ms)
            .target(Target::AtMost(20.0))
            .note(format!(
                "Store::append_chunks (every chunk, one transaction) then Store::finish_run, {samples} samples x 12 channels ({:.2} MB raw), SQLite WAL on {}; \
                 then a background WAL checkpoint of {checkpoint_ms:.1} ms (median), off the \
                 run-end path",
                mb(samples as u64 * 96),
                std::env::temp_dir().display()
            )),
        Figure::new(4, "run end as the server stores it (chunks streamed)", streamed_ms, "ms")
            .vs_faster("whole run at once, ms", persist_ms)
            .target(Target::AtMost(20.0))
            .note("after the run's 7 full chunks went in during the run (Store::append_chunk): the last partial chunk (Store::append_chunks), then Store::finish_run: row, metrics and verdicts"),
        Figure::new(4, "fetch 2000 points x 6 channels, cold", fetch_ms, "ms")
            .vs_faster("old codec, ms", legacy_fetch_ms)
            .target(Target::AtMost(10.0))
            .note(format!(
                "GET /api/runs/{{id}}/series?{SERIES_QUERY} (one keep-alive client, median)"
            )),
        Figure::new(4, "fetch 2000 points x 6 channels, warm", warm_ms, "ms")
            .vs_faster("cold, ms", fetch_ms)
            .target(Target::AtMost(10.0))
            .note("the same window again: finished runs' decimated series are cached"),
        Figure::new(4, "bytes per run", mb(bytes), "MB")
            .vs_faster("old codec, MB", mb(legacy_bytes))
            .target(Target::AtMost(3.0)),
    ])
}
