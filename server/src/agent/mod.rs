//! `wiprig agent`: a process on a rig host that takes runs from a wiprig server and carries
//! them out with the rig engine, on this host's links, serial devices and firmware builds.
//!
//! The agent pulls: it registers what it has, then long-polls for a run it may take, so it
//! needs no database credentials and no inbound port. While it runs a run it renews the run's
//! lease, streams the run's series chunks and live rows, and at the end sends the run's record,
//! resending it until a server acknowledges it. A server it cannot reach is retried with a
//! backoff, on the next server given if there are several (replicas of one service).
//!
//! A run whose lease was lost (the agent was cut off for longer than the lease, and the run
//! went to another rig) is stopped, and nothing more of it is sent.

mod http;

use crate::rig::campaign;
use crate::rig::link::{FirmwareCommand, LINKS, SerialDevices};
use crate::rig::series::{CHANNELS, Row};
use crate::runner::record::run_record;
use crate::runner::sink::{CHUNK_BACKLOG, Stop, StopCause, StoreSink};
use crate::store::{AgentInfo, ChunkRecord, ClaimedRun};
use axum::body::Bytes;
use http::{Failure, Http};
use hyper::StatusCode;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

/// What stops [`run`] (passed in: the binary cancels it on Ctrl-C, a bench or a test when done).
pub use tokio_util::sync::CancellationToken as Shutdown;

/// What the agent is.
#[derive(Debug, Clone)]
pub struct AgentSetup {
    /// The servers to report to, tried in turn.
    pub servers: Vec<String>,
    pub token: String,
    pub name: String,
    pub tags: Vec<String>,
    /// This host's serial allowlist (`[[serial]]` of its config).
    pub serial: Vec<crate::config::SerialDevice>,
    /// This host's `check-host` report, if one was made.
    pub host: Option<Value>,
}

/// How long a request may go unanswered (a long poll gets its poll on top).
const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// The longest wait between retries of a server that cannot be reached.
const MAX_BACKOFF: Duration = Duration::from_secs(10);
/// How often live rows go to the server.
const LIVE_BATCH: Duration = Duration::from_millis(200);

/// What registration gave.
struct Session {
    lease: Duration,
    poll: Duration,
}

/// Runs the agent until `shutdown`: registers, then takes and runs one run at a time.
pub async fn run(setup: AgentSetup, shutdown: CancellationToken) -> anyhow::Result<()> {
    let http = Arc::new(Http::new(setup.servers.clone(), setup.token.clone()));
    let devices = SerialDevices::allowlist(
        setup
            .serial
            .iter()
            .map(|d| (d.name.clone(), d.path.clone())),
    );
    let mut session = register(&http, &setup, &shutdown).await?;
    let mut backoff = Duration::from_millis(100);
    while !shutdown.is_cancelled() {
        let wait = REQUEST_TIMEOUT + session.poll;
        let claimed = tokio::select! {
            r = http.post("/api/agent/claim", "application/json", Bytes::new(), wait) => r,
            _ = shutdown.cancelled() => break,
        };
        match claimed {
            Ok(body) if body.is_empty() => backoff = Duration::from_millis(100),
            Ok(body) => {
                backoff = Duration::from_millis(100);
                let run: ClaimedRun = match serde_json::from_slice::<Value>(&body)
                    .ok()
                    .and_then(|v| serde_json::from_value(v["run"].clone()).ok())
                {
                    Some(r) => r,
                    None => {
                        eprintln!("wiprig agent: a claim answer did not parse; ignored");
                        continue;
                    }
                };
                carry_out(&http, &session, run, &devices).await;
            }
            Err(Failure::Status(StatusCode::CONFLICT, _)) => {
                // The server lost our registration (a new database): register again.
                session = register(&http, &setup, &shutdown).await?;
            }
            Err(Failure::Status(StatusCode::UNAUTHORIZED, e)) => {
                anyhow::bail!("the server refused the agent token: {e}");
            }
            Err(e) => {
                eprintln!("wiprig agent: waiting for work: {e}; retrying in {backoff:?}");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = shutdown.cancelled() => break,
                }
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
    eprintln!("wiprig agent: stopped");
    Ok(())
}

/// What this host offers.
fn info(setup: &AgentSetup) -> AgentInfo {
    let firmwares = crate::rig::spec::FIRMWARES
        .iter()
        .filter(|name| FirmwareCommand::named(name).is_some_and(|c| c.can_start()))
        .map(|s| s.to_string())
        .collect();
    AgentInfo {
        name: setup.name.clone(),
        tags: setup.tags.clone(),
        devices: setup.serial.iter().map(|d| d.name.clone()).collect(),
        links: LINKS.iter().map(|l| l.name.to_string()).collect(),
        firmwares,
        host: setup.host.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

/// Registers until a server answers; a refusal (bad token, bad name, other version) is an
/// error at once.
async fn register(
    http: &Http,
    setup: &AgentSetup,
    shutdown: &CancellationToken,
) -> anyhow::Result<Session> {
    let body = Bytes::from(serde_json::to_vec(&info(setup))?);
    let mut backoff = Duration::from_millis(100);
    loop {
        match http
            .post(
                "/api/agent/register",
                "application/json",
                body.clone(),
                REQUEST_TIMEOUT,
            )
            .await
        {
            Ok(answer) => {
                let v: Value = serde_json::from_slice(&answer)?;
                let session = v["session"].as_str().unwrap_or_default().to_string();
                let channels: Vec<String> =
                    serde_json::from_value(v["channels"].clone()).unwrap_or_default();
                if channels != CHANNELS {
                    anyhow::bail!("the server records other channels: {channels:?}");
                }
                http.set_identity(&setup.name, &session);
                eprintln!(
                    "wiprig agent: `{}` registered with {} (tags [{}])",
                    setup.name,
                    http.server(),
                    setup.tags.join(", ")
                );
                return Ok(Session {
                    lease: Duration::from_secs_f64(v["lease_s"].as_f64().unwrap_or(10.0)),
                    poll: Duration::from_secs_f64(v["poll_s"].as_f64().unwrap_or(20.0)),
                });
            }
            Err(Failure::Status(status, e)) => {
                anyhow::bail!("the server refused the registration ({status}): {e}")
            }
            Err(e) => {
                eprintln!("wiprig agent: cannot register yet: {e}; retrying in {backoff:?}");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = shutdown.cancelled() => anyhow::bail!("stopped before registering"),
                }
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
}

/// Sends `body` to `path` until a server takes it. `Ok(false)`: refused for good (403: the
/// lease is gone), so there is no point sending more of this run.
async fn deliver(
    http: &Http,
    path: &str,
    content_type: &str,
    body: Bytes,
    give_up: Duration,
) -> bool {
    let started = tokio::time::Instant::now();
    let mut backoff = Duration::from_millis(50);
    loop {
        match http
            .post(path, content_type, body.clone(), REQUEST_TIMEOUT)
            .await
        {
            Ok(_) => return true,
            Err(Failure::Status(StatusCode::FORBIDDEN, e)) => {
                eprintln!("wiprig agent: {path}: {e}");
                return false;
            }
            Err(e) => {
                if started.elapsed() > give_up {
                    eprintln!("wiprig agent: {path}: given up after {give_up:?}: {e}");
                    return false;
                }
                eprintln!("wiprig agent: {path}: {e}; retrying in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
}

/// A chunk as the chunk route takes it: every channel in order, little-endian f64.
fn chunk_body(chunk: &ChunkRecord) -> Bytes {
    let mut out = Vec::with_capacity(chunk.columns.len() * chunk.len() * 8);
    for column in &chunk.columns {
        for v in column {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Bytes::from(out)
}

/// Carries out one claimed run (see the module doc).
async fn carry_out(
    http: &Arc<Http>,
    session: &Session,
    claimed: ClaimedRun,
    devices: &SerialDevices,
) {
    let id = claimed.id;
    eprintln!(
        "wiprig agent: run {id} ({}), attempt {}",
        claimed.label, claimed.attempts
    );
    let base = format!("/api/agent/runs/{id}");
    let planned = match crate::runner::planned_run(&claimed) {
        Ok(p) => p,
        Err(e) => {
            let body = Bytes::from(json!({"error": e}).to_string());
            deliver(
                http,
                &format!("{base}/finish"),
                "application/json",
                body,
                Duration::MAX,
            )
            .await;
            return;
        }
    };
    let stop = Stop::default();
    let exclusive = claimed.exclusive;
    // Renewal: a third of the lease; a 403 or no renewal for a whole lease means it is gone.
    // Its answer also says when the run's campaign was cancelled: a run that has the rig to
    // itself then stops (a lockstep run finishes, in well under a second).
    let renewal = {
        let (http, stop, path) = (http.clone(), stop.clone(), format!("{base}/renew"));
        let lease = session.lease;
        tokio::spawn(async move {
            let mut renewed = tokio::time::Instant::now();
            loop {
                tokio::time::sleep(crate::runner::renew_every(lease)).await;
                match http
                    .post(&path, "application/json", Bytes::new(), lease)
                    .await
                {
                    Ok(answer) => {
                        renewed = tokio::time::Instant::now();
                        let cancel = serde_json::from_slice::<Value>(&answer)
                            .is_ok_and(|v| v["cancel"] == true);
                        if cancel && exclusive {
                            stop.request(StopCause::Cancelled);
                        }
                    }
                    Err(Failure::Status(StatusCode::FORBIDDEN, _)) => break,
                    Err(e) if renewed.elapsed() < lease => {
                        eprintln!("wiprig agent: run {id}: lease not renewed yet: {e}");
                    }
                    Err(_) => break,
                }
            }
            eprintln!("wiprig agent: run {id}: lease lost; stopping the run");
            stop.request(StopCause::LeaseLost);
        })
    };
    let (live_tx, mut live_rx) = mpsc::channel::<Row>(crate::runner::live::LOOP_BACKLOG);
    let live = {
        let (http, path) = (http.clone(), format!("{base}/live"));
        tokio::spawn(async move {
            let mut batch: Vec<[f64; CHANNELS.len()]> = Vec::new();
            let mut tick = tokio::time::interval(LIVE_BATCH);
            loop {
                tokio::select! {
                    row = live_rx.recv() => match row {
                        Some(r) => batch.push(r.0),
                        None => break,
                    },
                    _ = tick.tick() => {
                        if !batch.is_empty() {
                            // Live rows are for viewers: one try, never a retry that delays.
                            let body = Bytes::from(json!({"rows": std::mem::take(&mut batch)}).to_string());
                            let _ = http.post(&path, "application/json", body, LIVE_BATCH * 5).await;
                        }
                    }
                }
            }
        })
    };
    let (chunk_tx, mut chunk_rx) = mpsc::channel::<ChunkRecord>(CHUNK_BACKLOG);
    let (recycle_tx, recycle_rx) = std::sync::mpsc::channel();
    let uploads = {
        let (http, stop, base) = (http.clone(), stop.clone(), base.clone());
        let lease = session.lease;
        tokio::spawn(async move {
            while let Some(chunk) = chunk_rx.recv().await {
                if stop.cause() == Some(StopCause::LeaseLost) {
                    continue;
                }
                let path = format!(
                    "{base}/chunk?index={}&first_sample={}&n={}",
                    chunk.index,
                    chunk.first_sample,
                    chunk.len()
                );
                if !deliver(
                    &http,
                    &path,
                    "application/octet-stream",
                    chunk_body(&chunk),
                    lease * 2,
                )
                .await
                {
                    stop.request(StopCause::LeaseLost);
                }
                let _ = recycle_tx.send(chunk.columns);
            }
        })
    };
    let mut sink = StoreSink {
        live: live_tx,
        chunks: chunk_tx,
        recycled: recycle_rx,
        stop: stop.clone(),
    };
    let devices = devices.clone();
    let result =
        tokio::task::spawn_blocking(move || campaign::run(&planned, &devices, &mut sink)).await;
    let _ = uploads.await;
    let _ = live.await;
    if stop.cause() == Some(StopCause::LeaseLost) {
        renewal.abort();
        eprintln!("wiprig agent: run {id}: not reported (its lease went elsewhere)");
        return;
    }
    let end = match result {
        Ok(Ok(r)) => match run_record(&r) {
            Ok(record) => json!({"record": record}),
            Err(e) => json!({"error": format!("cannot record the result: {e}")}),
        },
        Ok(Err(e)) => json!({"error": e.to_string()}),
        Err(e) => json!({"error": format!("the run panicked: {e}")}),
    };
    // Until a server acknowledges it (a finished run is never dropped), unless the lease is
    // gone for good; the lease is renewed meanwhile.
    if deliver(
        http,
        &format!("{base}/finish"),
        "application/json",
        Bytes::from(end.to_string()),
        Duration::MAX,
    )
    .await
    {
        eprintln!("wiprig agent: run {id}: reported");
    }
    renewal.abort();
}
