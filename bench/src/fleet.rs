//! The fleet: how long a claim from the database's queue takes (against the single-process
//! start of a run it replaced, `queued -> running` by id), and the throughput of a lockstep
//! sweep carried out by 1, 2 and 3 rig agents through a coordinator that runs nothing itself
//! (`workers = 0`), against the same sweep on one server's own workers, all in this
//! invocation. The agents are the `wiprig agent` code, in this process, over real HTTP. Each
//! figure is measured on a SQLite file and, when PostgreSQL is installed, on a throwaway
//! PostgreSQL cluster the bench starts and stops (the fleet's database).

use super::api::Server;
use super::http::Conn;
use super::{Figure, Options, quantile};
use std::time::{Duration, Instant};
use wiprig_server::config::{Fleet, ServerConfig};
use wiprig_server::store::throwaway::ThrowawayCluster;
use wiprig_server::store::{Claimer, NewCampaign, NewRun, RunRoute, Store};

const AGENT_TOKEN: &str = "bench-agent-token";

pub fn measure(opts: &Options) -> anyhow::Result<Vec<Figure>> {
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let mut figures = Vec::new();
        let sqlite = Backend::Sqlite;
        figures.extend(claims(opts, &sqlite).await?);
        figures.extend(throughput(opts, &sqlite).await?);
        match ThrowawayCluster::start() {
            Ok(cluster) => {
                let pg = Backend::Postgres(cluster.url());
                figures.extend(claims(opts, &pg).await?);
                figures.extend(throughput(opts, &pg).await?);
            }
            Err(e) => opts.say(format!("fleet: no PostgreSQL figures: {e}")),
        }
        Ok(figures)
    })
}

/// Where a figure's database is.
enum Backend {
    /// A new SQLite file per measurement.
    Sqlite,
    /// A throwaway cluster, a new database in it per measurement.
    Postgres(String),
}

impl Backend {
    fn label(&self) -> &'static str {
        match self {
            Backend::Sqlite => "SQLite",
            Backend::Postgres(_) => "PostgreSQL",
        }
    }

    /// A store and the temp dir to remove after it, if any.
    async fn open(&self, name: &str) -> anyhow::Result<(Store, Option<std::path::PathBuf>)> {
        match self {
            Backend::Sqlite => {
                let dir = std::env::temp_dir()
                    .join(format!("wiprig-bench-fleet-{}-{name}", std::process::id()));
                let _ = std::fs::remove_dir_all(&dir);
                std::fs::create_dir_all(&dir)?;
                let db = dir.join("fleet.sqlite").to_string_lossy().into_owned();
                Ok((Store::open(&db).await?, Some(dir)))
            }
            Backend::Postgres(url) => {
                // A database of its own per measurement, so none sees another's runs.
                let admin = sqlx::PgPool::connect(url).await?;
                let db = format!("bench_{}", name.replace('-', "_"));
                sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {db}")))
                    .execute(&admin)
                    .await?;
                admin.close().await;
                let url = format!(
                    "{}/{db}",
                    url.rsplit_once('/').map_or(url.as_str(), |(base, _)| base)
                );
                Ok((Store::open(&url).await?, None))
            }
        }
    }
}

async fn close(store: Store, dir: Option<std::path::PathBuf>) {
    store.close().await;
    if let Some(dir) = dir {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// Claim latency over `n` queued runs, against `mark_run_running` on as many.
async fn claims(opts: &Options, backend: &Backend) -> anyhow::Result<Vec<Figure>> {
    let n = if opts.quick { 100 } else { 1000 };
    let (store, dir) = backend.open("claims").await?;
    let db = backend.label();
    let spec = serde_json::json!({"name": "bench"});
    let route = RunRoute::any_lockstep();
    let runs: Vec<NewRun> = (0..n)
        .map(|i| NewRun {
            campaign_id: 0,
            ordinal: i,
            label: "r",
            sweep_values: &[],
            run_spec: &spec,
            seed: 1,
            link: "in-process",
            route,
        })
        .collect();
    let campaign = NewCampaign {
        name: "bench",
        preset: None,
        seed: 1,
        spec: &spec,
    };
    let (_, claimable) = store.create_campaign_with_runs(&campaign, &runs).await?;
    let (_, markable) = store.create_campaign_with_runs(&campaign, &runs).await?;
    let claimer = Claimer {
        owner: "agent:bench:1",
        rig: "bench",
        tags: &[],
        devices: &[],
        exclusive_ok: true,
        lease_ms: 60_000,
    };
    opts.say(format!("fleet: {n} claims against {n} direct starts, {db}"));
    let mut claim_ms = Vec::with_capacity(n as usize);
    for _ in &claimable {
        let t = Instant::now();
        anyhow::ensure!(
            store.claim_run(&claimer).await?.is_some(),
            "a claim found nothing"
        );
        claim_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    // The claims took the first campaign's runs; these are the second's, started by id.
    let mut mark_ms = Vec::with_capacity(n as usize);
    for id in &markable {
        let t = Instant::now();
        store.mark_run_running(*id).await?;
        mark_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    close(store, dir).await;
    claim_ms.sort_by(f64::total_cmp);
    mark_ms.sort_by(f64::total_cmp);
    Ok(vec![
        Figure::new(
            7,
            format!("fleet: claim latency p50, {db}"),
            quantile(&claim_ms, 0.5),
            "ms",
        )
        .vs(
            "single-process start of a run by id",
            quantile(&mark_ms, 0.5),
        ),
        Figure::new(
            7,
            format!("fleet: claim latency p99, {db}"),
            quantile(&claim_ms, 0.99),
            "ms",
        )
        .vs(
            "single-process start of a run by id",
            quantile(&mark_ms, 0.99),
        ),
    ])
}

/// A lockstep Monte Carlo of `runs` short paper-b pushes, as an API request.
fn sweep_body(runs: u32) -> String {
    format!(
        r#"{{"spec": {{"name": "fleet-bench", "link": "in-process", "seed": 4,
        "scenarios": [{{"name": "push", "duration_s": 5,
          "disturbance": {{"segments": [{{"type": "half_sine", "start_s": 0.5, "duration_s": 1, "peak_n": 40}}]}}}}],
        "sweep": {{"monte_carlo": {{"runs": {runs}, "seed": 9, "ranges": {{"push_scale": [0.5, 1.5]}}}}}}}}}}"#
    )
}

/// Seconds from submitting the sweep to its campaign's end on `server`.
async fn sweep_wall(server: &Server, store: &Store, runs: u32) -> anyhow::Result<f64> {
    let mut conn = Conn::open(server.addr).await?;
    let t = Instant::now();
    let created = conn
        .request("POST", "/api/campaigns", Some(&sweep_body(runs)))
        .await?;
    anyhow::ensure!(created.status == 202, "submission: {}", created.status);
    let id = serde_json::from_slice::<serde_json::Value>(&created.body)?["id"]
        .as_i64()
        .unwrap_or_default();
    loop {
        let c = store
            .get_campaign(id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("no campaign"))?;
        if c.status.is_terminal() {
            anyhow::ensure!(
                c.runs_finished == u64::from(runs),
                "{} of {runs} runs",
                c.runs_finished
            );
            return Ok(t.elapsed().as_secs_f64());
        }
        anyhow::ensure!(
            t.elapsed() < Duration::from_secs(600),
            "the sweep did not end"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn throughput(opts: &Options, backend: &Backend) -> anyhow::Result<Vec<Figure>> {
    let runs: u32 = if opts.quick { 12 } else { 60 };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let db = backend.label();
    // The single process: the server's own workers, one per core.
    let (store, dir) = backend.open("local").await?;
    let server = Server::start(store.clone(), cores).await?;
    opts.say(format!(
        "fleet: {runs} runs on one server's {cores} workers, {db}"
    ));
    let local = f64::from(runs) / sweep_wall(&server, &store, runs).await?;
    server.stop().await;
    close(store, dir).await;

    let mut figures = Vec::new();
    for agents in 1..=3usize {
        let (store, dir) = backend.open(&format!("agents-{agents}")).await?;
        let config = ServerConfig {
            workers: 0,
            agent_token: Some(AGENT_TOKEN.into()),
            fleet: Fleet {
                poll_s: 1.0,
                ..Fleet::default()
            },
            ..ServerConfig::default()
        };
        let server = Server::start_with(store.clone(), config).await?;
        let stop = wiprig_server::agent::Shutdown::new();
        let mut tasks = Vec::new();
        for k in 0..agents {
            let setup = wiprig_server::agent::AgentSetup {
                servers: vec![format!("http://{}", server.addr)],
                token: AGENT_TOKEN.into(),
                name: format!("bench-{agents}-{k}"),
                tags: vec![],
                serial: vec![],
                host: None,
            };
            tasks.push(tokio::spawn(wiprig_server::agent::run(setup, stop.clone())));
        }
        // Every agent of this round registered before the clock starts (on PostgreSQL the
        // earlier rounds' agents are still listed: they are named per round).
        let names: Vec<String> = (0..agents).map(|k| format!("bench-{agents}-{k}")).collect();
        while store
            .list_agents()
            .await?
            .iter()
            .filter(|a| names.contains(&a.info.name))
            .count()
            < agents
        {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        opts.say(format!("fleet: {runs} runs on {agents} agent(s), {db}"));
        let rate = f64::from(runs) / sweep_wall(&server, &store, runs).await?;
        stop.cancel();
        for t in tasks {
            let _ = t.await;
        }
        server.stop().await;
        close(store, dir).await;
        figures.push(
            Figure::new(
                7,
                format!("fleet: sweep throughput, {agents} agent(s), {db}"),
                rate,
                "runs/s",
            )
            .vs(format!("one server's {cores} workers"), local)
            .note("agents in this process over HTTP to a coordinator with workers = 0"),
        );
    }
    Ok(figures)
}
