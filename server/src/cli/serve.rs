//! `wiprig serve`: the HTTP server a lab leaves running next to the rig.

use crate::config::ServerConfig;
use anyhow::Context;
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
// A flag given twice takes its last value, as a later flag overrides the config file (test
// harnesses and wrapper scripts append their own).
#[command(args_override_self = true)]
pub struct ServeArgs {
    /// Configuration file (TOML: bind, db, token, workers, [limits], [[serial]] allowlist).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Address to listen on [default: 127.0.0.1:8080, or the config's `bind`].
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// The database: an SQLite file, created and migrated on first start [default: wiprig.db],
    /// or a PostgreSQL URL (`postgres://USER@HOST:PORT/DB`), migrated on first start.
    #[arg(long)]
    db: Option<String>,
    /// Lockstep runs at once [default: the number of cores]; 0 makes this server a coordinator
    /// that runs nothing itself (rig agents and other replicas run its campaigns).
    #[arg(long)]
    workers: Option<usize>,
    /// Seconds per rate of the host's real-time check at start (0: skip it) [default: 0.25].
    #[arg(long, value_name = "SECONDS")]
    host_check_s: Option<f64>,
}

/// How long lockstep runs in progress may take to finish on shutdown before they are stopped
/// (real-time and serial runs stop at once).
const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// The configuration: the file's, then the flags on top, checked as a whole.
fn config(args: &ServeArgs) -> anyhow::Result<ServerConfig> {
    let mut config = match &args.config {
        Some(path) => ServerConfig::load(path)?,
        None => ServerConfig::default(),
    };
    if let Some(bind) = args.bind {
        config.bind = bind;
    }
    if let Some(db) = &args.db {
        config.db.clone_from(db);
    }
    if let Some(w) = args.workers {
        config.workers = w;
    }
    if let Some(s) = args.host_check_s {
        config.host_check_s = s;
    }
    config.check()?;
    Ok(config)
}

pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    let config = config(args)?;
    super::sigbus::exit_on_sigbus();
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async {
        let store = crate::store::Store::open(&config.db)
            .await
            .with_context(|| format!("cannot open the database {}", config.db))?;
        let interrupted = store.recover_interrupted().await.context("recovery")?;
        if interrupted > 0 {
            eprintln!("wiprig: marked {interrupted} run(s) left running by a crash as interrupted");
        }
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .with_context(|| format!("cannot listen on {}", config.bind))?;
        eprintln!(
            "wiprig: listening on http://{} ({} worker(s), token {})",
            listener.local_addr()?,
            config.workers,
            if config.requires_token() {
                "required"
            } else {
                "off"
            }
        );
        let host_check_s = config.host_check_s;
        let state = crate::api::AppState::new(store.clone(), config);
        let runner = state.runner.clone();
        runner.check_host(host_check_s);
        // The signal first stops the queue (so SSE streams and runs end), then HTTP drains.
        let (stopped_tx, stopped_rx) = tokio::sync::oneshot::channel::<()>();
        let queue = runner.clone();
        tokio::spawn(async move {
            shutdown_signal().await;
            queue.shutdown(SHUTDOWN_GRACE).await;
            let _ = stopped_tx.send(());
        });
        crate::api::serve(listener, state, async {
            let _ = stopped_rx.await;
        })
        .await
        .context("server failed")?;
        // Flush the WAL into the database file before exiting, unless the files can no longer
        // be written: then closing would write to a memory-mapped file the kernel refuses with
        // SIGBUS. Exit at once instead, with no destructor closing a connection on the way out;
        // what was committed is in the WAL and replayed at the next open.
        if let Err(e) = store.check_writable() {
            eprintln!(
                "wiprig: error: cannot close the database cleanly: {e}; exiting without a \
                 checkpoint (committed data stays in the write-ahead log)"
            );
            eprintln!("wiprig: stopped");
            std::process::exit(2);
        }
        store.close().await;
        eprintln!("wiprig: stopped");
        Ok(())
    })
}

/// Completes on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    eprintln!("wiprig: shutting down: no new runs; storing the runs in progress");
}
