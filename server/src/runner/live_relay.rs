//! Replicas tell each other over PostgreSQL's LISTEN/NOTIFY: that the queue has work (channel
//! `wiprig_queue`, so a campaign stored on one replica wakes the others' workers and agents'
//! long polls at once instead of at their next poll), and live rows. Every replica relays the
//! events of the runs it carries out or is sent by an agent, and delivers the other replicas'
//! to its own viewers. So a viewer on any replica sees a run wherever it runs, one batch (a
//! fifth of a second) behind. NOTIFY is not stored: a replica that is down misses rows, never
//! samples (the series is in the chunks).

use super::live::{LiveEvent, LiveHub};
use crate::rig::series::{CHANNELS, Row};
use crate::store::RunId;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

const CHANNEL: &str = "wiprig_live";
/// Says the queue may have work; the payload is the sender's origin.
pub const QUEUE_CHANNEL: &str = "wiprig_queue";
/// PostgreSQL refuses a NOTIFY payload of 8000 bytes or more; batches are split below that.
const MAX_PAYLOAD: usize = 7000;

#[derive(Serialize, Deserialize)]
struct Message {
    /// The replica that sent it (it ignores its own).
    origin: String,
    run: RunId,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    rows: Vec<[f64; CHANNELS.len()]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    end: Option<String>,
}

/// Starts relaying `hub`'s events through `pool`, delivering the other replicas', and bumping
/// `queue_changed` when another replica says the queue has work.
pub fn start(
    hub: &LiveHub,
    pool: sqlx::PgPool,
    origin: String,
    queue_changed: tokio::sync::watch::Sender<u64>,
) {
    let (tx, rx) = mpsc::unbounded_channel();
    hub.relay_to(tx);
    tokio::spawn(send(pool.clone(), origin.clone(), rx));
    tokio::spawn(listen(hub.clone(), pool, origin, queue_changed));
}

/// Tells the other replicas the queue may have work (best effort: they poll anyway).
pub async fn announce_work(pool: &sqlx::PgPool, origin: &str) {
    let _ = sqlx::query("SELECT pg_notify($1, $2)")
        .bind(QUEUE_CHANNEL)
        .bind(origin)
        .execute(pool)
        .await;
}

fn payloads(origin: &str, run: RunId, event: &LiveEvent) -> Vec<String> {
    let encode = |rows: &[Row], end: Option<String>| {
        serde_json::to_string(&Message {
            origin: origin.to_string(),
            run,
            rows: rows.iter().map(|r| r.0).collect(),
            end,
        })
        .unwrap_or_default()
    };
    match event {
        LiveEvent::End(status) => vec![encode(&[], Some(status.clone()))],
        LiveEvent::Samples(rows) => {
            let mut out = Vec::new();
            let mut pending: &[Row] = rows;
            // Halve until a piece fits (a row is ~250 bytes, so a batch of 10 is one piece).
            while !pending.is_empty() {
                let mut n = pending.len();
                let mut text = encode(&pending[..n], None);
                while text.len() > MAX_PAYLOAD && n > 1 {
                    n /= 2;
                    text = encode(&pending[..n], None);
                }
                out.push(text);
                pending = &pending[n..];
            }
            out
        }
    }
}

async fn send(
    pool: sqlx::PgPool,
    origin: String,
    mut events: mpsc::UnboundedReceiver<(RunId, LiveEvent)>,
) {
    while let Some((run, event)) = events.recv().await {
        for payload in payloads(&origin, run, &event) {
            // A lost notification costs viewers elsewhere a batch of rows, nothing stored.
            let _ = sqlx::query("SELECT pg_notify($1, $2)")
                .bind(CHANNEL)
                .bind(payload)
                .execute(&pool)
                .await;
        }
    }
}

async fn listen(
    hub: LiveHub,
    pool: sqlx::PgPool,
    origin: String,
    queue_changed: tokio::sync::watch::Sender<u64>,
) {
    loop {
        let mut listener = match sqlx::postgres::PgListener::connect_with(&pool).await {
            Ok(l) => l,
            Err(e) => {
                eprintln!("wiprig: live relay: cannot listen: {e}; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        if let Err(e) = listener.listen_all([CHANNEL, QUEUE_CHANNEL]).await {
            eprintln!("wiprig: live relay: cannot listen: {e}; retrying");
            tokio::time::sleep(Duration::from_secs(1)).await;
            continue;
        }
        loop {
            match listener.recv().await {
                Ok(n) if n.channel() == QUEUE_CHANNEL => {
                    if n.payload() != origin {
                        queue_changed.send_modify(|k| *k = k.wrapping_add(1));
                    }
                }
                Ok(n) => {
                    let Ok(m) = serde_json::from_str::<Message>(n.payload()) else {
                        continue;
                    };
                    if m.origin == origin {
                        continue;
                    }
                    let event = match m.end {
                        Some(status) => LiveEvent::End(status),
                        None => LiveEvent::Samples(Arc::new(m.rows.into_iter().map(Row).collect())),
                    };
                    hub.deliver(m.run, event);
                }
                Err(e) => {
                    eprintln!("wiprig: live relay: {e}; reconnecting");
                    break;
                }
            }
        }
    }
}
