//! `wiprig serve`: the HTTP server a lab leaves running next to the rig.

use anyhow::Context;
use clap::Args;
use std::net::SocketAddr;

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    /// SQLite database file (created and migrated on first start).
    #[arg(long, default_value = "wiprig.db")]
    db: String,
}

pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async {
        let store = crate::store::Store::open(&args.db)
            .await
            .with_context(|| format!("cannot open the database {}", args.db))?;
        let interrupted = store.recover_interrupted().await.context("recovery")?;
        if interrupted > 0 {
            eprintln!("wiprig: marked {interrupted} run(s) left running by a crash as interrupted");
        }
        let listener = tokio::net::TcpListener::bind(args.bind)
            .await
            .with_context(|| format!("cannot listen on {}", args.bind))?;
        eprintln!("wiprig: listening on http://{}", listener.local_addr()?);
        let state = crate::api::AppState::new(store.clone());
        crate::api::serve(listener, state, shutdown_signal())
            .await
            .context("server failed")?;
        // Flush the WAL into the database file before exiting.
        store.close().await;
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
    eprintln!("wiprig: shutting down");
}
