//! Item 5: the API under load. 200 readers on keep-alive connections (the load generator is
//! [`super::http`], on its own runtime thread) GET `/api/runs/{id}/series` (2000 points, 6
//! channels) of a stored 60 s run while a 1 kHz real-time pty run, submitted through
//! `POST /api/campaigns`, proceeds in the same server process. Two kinds of reader: closed loop
//! (each sends its next request as soon as the last answer arrived: the server's saturation) and
//! paced (each asks once a second, like a dashboard). The baseline is the same load with no run
//! in progress.

use super::http::Conn;
use super::store::SERIES_QUERY;
use super::{Figure, Options, Target, quantile};
use anyhow::Context;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wiprig_server::api::{self, AppState};
use wiprig_server::config::ServerConfig;
use wiprig_server::store::{RunId, RunStatus, Store};

pub(super) const READERS: usize = 200;
pub(super) const PACE: Duration = Duration::from_secs(1);

/// The API server on an ephemeral local port, in the caller's runtime.
pub struct Server {
    pub addr: SocketAddr,
    state: AppState,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl Server {
    pub async fn start(store: Store, workers: usize) -> anyhow::Result<Self> {
        let config = ServerConfig {
            workers,
            ..ServerConfig::default()
        };
        Self::start_with(store, config).await
    }

    pub async fn start_with(store: Store, config: ServerConfig) -> anyhow::Result<Self> {
        let state = AppState::new(store, config);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(api::serve(listener, state.clone(), async {
            let _ = stopped.await;
        }));
        Ok(Self {
            addr,
            state,
            stop,
            task,
        })
    }

    pub async fn stop(self) {
        self.state.runner.shutdown(Duration::from_secs(5)).await;
        let _ = self.stop.send(());
        let _ = self.task.await;
    }
}

/// Latencies (ms, sorted) of `READERS` readers of `path` until `done` is set.
pub(super) fn load(
    addr: SocketAddr,
    path: String,
    pace: Option<Duration>,
    done: Arc<AtomicBool>,
) -> std::thread::JoinHandle<anyhow::Result<Vec<f64>>> {
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        rt.block_on(async move {
            let mut tasks = tokio::task::JoinSet::new();
            for i in 0..READERS {
                let (path, done) = (path.clone(), done.clone());
                tasks.spawn(async move {
                    let mut conn = Conn::open(addr).await?;
                    let mut ms = Vec::new();
                    let offset = pace.map(|p| p.mul_f64(i as f64 / READERS as f64));
                    let epoch = tokio::time::Instant::now() + offset.unwrap_or_default();
                    let mut k = 0u32;
                    while !done.load(Ordering::Relaxed) {
                        if let Some(p) = pace {
                            tokio::time::sleep_until(epoch + p * k).await;
                            k += 1;
                        }
                        let start = Instant::now();
                        let r = conn.get(&path).await?;
                        anyhow::ensure!(r.status == 200, "GET {path}: {}", r.status);
                        ms.push(start.elapsed().as_secs_f64() * 1e3);
                    }
                    anyhow::Ok(ms)
                });
            }
            let mut all = Vec::new();
            while let Some(r) = tasks.join_next().await {
                all.extend(r??);
            }
            all.sort_by(f64::total_cmp);
            Ok(all)
        })
    })
}

/// Load for `secs` with nothing else running.
async fn idle_load(
    addr: SocketAddr,
    path: &str,
    pace: Option<Duration>,
    secs: f64,
) -> anyhow::Result<Vec<f64>> {
    let done = Arc::new(AtomicBool::new(false));
    let h = load(addr, path.to_string(), pace, done.clone());
    tokio::time::sleep(Duration::from_secs_f64(secs)).await;
    done.store(true, Ordering::Relaxed);
    tokio::task::spawn_blocking(move || h.join().expect("load thread")).await?
}

/// Submits a 1 kHz real-time pty run, loads the API while it runs (unless `load` is false: the
/// overruns' baseline); latencies and its overruns.
async fn loaded_run(
    server: &Server,
    store: &Store,
    path: &str,
    pace: Option<Duration>,
    secs: f64,
    load: bool,
) -> anyhow::Result<(Vec<f64>, f64, f64)> {
    let spec = super::realtime::realtime_spec(1000, secs);
    let body = serde_json::json!({ "spec": spec }).to_string();
    let mut conn = Conn::open(server.addr).await?;
    let r = conn.request("POST", "/api/campaigns", Some(&body)).await?;
    anyhow::ensure!(
        r.status == 202,
        "POST /api/campaigns: {} {}",
        r.status,
        String::from_utf8_lossy(&r.body)
    );
    let created: serde_json::Value = serde_json::from_slice(&r.body)?;
    let campaign = created["id"].as_i64().context("no campaign id")?;
    let run_id: RunId = loop {
        let runs = store.list_runs(campaign).await?;
        let run = runs.first().context("the campaign has no run")?;
        match run.status {
            RunStatus::Queued => tokio::time::sleep(Duration::from_millis(5)).await,
            RunStatus::Running => break run.id,
            other => anyhow::bail!("the real-time run ended before the load began: {other}"),
        }
    };
    let started = Instant::now();
    let done = Arc::new(AtomicBool::new(false));
    let h = load.then(|| self::load(server.addr, path.to_string(), pace, done.clone()));
    loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let run = store.get_run(run_id).await?.context("the run vanished")?;
        if run.status != RunStatus::Running {
            break;
        }
    }
    let loaded_s = started.elapsed().as_secs_f64();
    done.store(true, Ordering::Relaxed);
    let ms = match h {
        Some(h) => tokio::task::spawn_blocking(move || h.join().expect("load thread")).await??,
        None => Vec::new(),
    };
    let run = store.get_run(run_id).await?.context("the run vanished")?;
    anyhow::ensure!(
        run.status == RunStatus::Completed,
        "the real-time run ended {}: {:?}",
        run.status,
        run.error
    );
    let overruns = run
        .timing
        .as_ref()
        .and_then(|t| t["overruns"].as_f64())
        .unwrap_or(f64::NAN);
    Ok((ms, overruns, loaded_s))
}

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let (idle_s, run_s) = if opts.quick { (2.0, 5.0) } else { (5.0, 20.0) };
    let mut spec = super::paper_b_hfmc_on();
    spec.link = wiprig_rig::link::LinkKind::Wire;
    let (_, result, series) = super::lockstep::time_run(&spec, &spec.link.clone())?;
    let recorded = super::Recorded::of(&result, &series)?;
    let db = super::scratch_path("api");
    super::remove_db(&db);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let out = runtime.block_on(async {
        let store = Store::open(&db.to_string_lossy()).await?;
        let id = super::store::new_run(&store, &spec).await?;
        recorded.persist(&store, id, 0).await?;
        let server = Server::start(store.clone(), 2).await?;
        let path = format!("/api/runs/{id}/series?{SERIES_QUERY}");
        let mut figures = Vec::new();
        opts.say(format!("api: a 1 kHz pty run of {run_s} s, no readers"));
        let (_, quiet_overruns, _) = loaded_run(&server, &store, &path, None, run_s, false).await?;
        for (pace, what) in [
            (None, "closed-loop readers"),
            (Some(PACE), "readers at 1 req/s each"),
        ] {
            opts.say(format!("api: {READERS} {what}, no run"));
            let idle = idle_load(server.addr, &path, pace, idle_s).await?;
            opts.say(format!(
                "api: {READERS} {what}, during a 1 kHz pty run of {run_s} s"
            ));
            let (busy, overruns, loaded_s) =
                loaded_run(&server, &store, &path, pace, run_s, true).await?;
            let rate = busy.len() as f64 / loaded_s;
            figures.push(
                Figure::new(
                    5,
                    format!("API p99, {READERS} {what}"),
                    quantile(&busy, 0.99),
                    "ms",
                )
                .vs("no run in progress, ms", quantile(&idle, 0.99))
                .target(Target::AtMost(10.0))
                .note(format!(
                    "p50 {:.2} ms, max {:.1} ms, {} requests, {rate:.0} req/s during the run",
                    quantile(&busy, 0.5),
                    busy.last().copied().unwrap_or(f64::NAN),
                    busy.len()
                )),
            );
            figures.push(
                Figure::new(5, format!("run overruns under {what}"), overruns, "")
                    .vs("the same run, no readers", quiet_overruns)
                    .target(Target::AtMost(0.0)),
            );
        }
        server.stop().await;
        store.close().await;
        anyhow::Ok(figures)
    });
    super::remove_db(&db);
    out
}
