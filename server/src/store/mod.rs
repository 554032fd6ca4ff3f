//! The campaign store: one SQLite file (WAL) holding campaigns, their runs, per-run metrics and
//! verdicts, and the full-rate series as lossless BLOB chunks. Schema: `migrations/`, embedded
//! with `sqlx::migrate!` and applied by [`Store::open`].
//!
//! Runtime queries only (no compile-time macros, no `DATABASE_URL`). The rig loop never awaits
//! the store: a running run's chunks arrive through [`Store::append_chunk`] from a writer task
//! (so a crash keeps the data so far), and the run's end (row, metrics, verdicts) is written
//! once, in one transaction, by [`Store::finish_run`], after its last chunk.
//!
//! The store knows only its own records ([`record`]): it imports nothing from the rig, so a
//! second backend or another producer of runs (a rig agent) needs no rig types to store one.

mod codec;
mod connection;
mod error;
mod parallel;
mod reserve;

use serde_json::Value;
use sqlx::FromRow;
use std::collections::BTreeMap;
use std::str::FromStr;

pub use codec::{DEFLATE, RAW, XOR_SHUFFLE_DEFLATE};
pub use connection::{Store, StoreOptions};
pub use error::StoreError;
pub use record::{ChunkRecord, RunRecord, TIME_CHANNEL, VerdictRecord};
pub use reserve::RESERVE_BYTES;
pub use types::*;

/// SQL text built only from this module's constants and generated `?N` placeholders (never
/// from a caller's string: those are always bound), in the dialect of `$store`'s backend (see
/// [`sql`]).
macro_rules! sqlf {
    ($store:expr, $($arg:tt)*) => {
        sqlx::AssertSqlSafe($store.dialect().translate(&format!($($arg)*)))
    };
}

/// `$body` once per backend: `$pool` is the backend's `$role` pool (`writer` or `reader`) and
/// `DB` its sqlx database type, so one query text and one set of binds serve both.
macro_rules! on_pool {
    ($store:expr, $role:ident, |$pool:ident| $body:expr) => {
        match &$store.backend {
            $crate::store::connection::Backend::Sqlite(db) => {
                #[allow(dead_code)]
                type DB = sqlx::Sqlite;
                let $pool = &db.$role;
                $body
            }
            $crate::store::connection::Backend::Postgres(db) => {
                #[allow(dead_code)]
                type DB = sqlx::Postgres;
                let $pool = &db.$role;
                $body
            }
        }
    };
}

/// `$body` once per backend with `$tx` a write transaction begun on it (see
/// [`connection`]); the body commits it.
macro_rules! in_write_tx {
    ($store:expr, |$tx:ident| $body:expr) => {
        match &$store.backend {
            $crate::store::connection::Backend::Sqlite(db) => {
                #[allow(dead_code)]
                type DB = sqlx::Sqlite;
                #[allow(unused_mut)]
                let mut $tx = db.begin_write().await?;
                $body
            }
            $crate::store::connection::Backend::Postgres(db) => {
                #[allow(dead_code)]
                type DB = sqlx::Postgres;
                #[allow(unused_mut)]
                let mut $tx = db.begin_write().await?;
                $body
            }
        }
    };
}

mod agents;
mod queue;
mod record;
mod run_end;
mod series;
mod sql;
pub mod throwaway;
mod types;

pub use agents::{AgentInfo, AgentRow};
pub use queue::{ClaimedRun, Claimer, Expired, Renewal, rig_may_take};
pub use sql::Dialect;
use sql::NOW;

use error::invalid;
use types::{CampaignRaw, RunRaw};

const CAMPAIGN_SELECT: &str = "SELECT c.id, c.name, c.preset, c.spec, c.seed, c.status, c.kind, \
     c.created_at, c.started_at, c.finished_at, c.error, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id) AS runs_total, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id \
        AND r.status NOT IN ('queued', 'running')) AS runs_finished, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id AND r.verdict = 'pass' \
        AND r.invalid IS NULL) AS runs_passed, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id AND r.verdict = 'fail' \
        AND r.status = 'completed' AND r.invalid IS NULL) AS runs_failed, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id \
        AND r.status IN ('error', 'link_lost', 'interrupted') AND r.invalid IS NULL) AS runs_errored, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id AND r.invalid IS NOT NULL) \
        AS runs_invalid, \
     (SELECT count(*) FROM runs r WHERE r.campaign_id = c.id AND r.status = 'cancelled') AS runs_cancelled, \
     (SELECT \u{1}firmwares\u{1} FROM runs r \
        WHERE r.campaign_id = c.id AND r.firmware_name IS NOT NULL) AS firmware \
     FROM campaigns c";

const RUN_SELECT: &str = "SELECT id, campaign_id, ordinal, label, sweep_values, status, verdict, \
     \"end\", run_spec, seed, link, firmware_name, firmware_version, firmware_capabilities, \
     protocol_version, metrics, timing, realtime, dut_reports, error, started_at, finished_at, \
     invalid, budget, host, rig, attempts, requires FROM runs";

const CAMPAIGN_FILTER: &str = " WHERE (?1 IS NULL OR c.status = ?1) \
     AND (?2 IS NULL OR c.preset = ?2) \
     AND (?3 IS NULL OR EXISTS (SELECT 1 FROM runs r WHERE r.campaign_id = c.id \
        AND (r.firmware_name = ?3 OR r.firmware_version = ?3 \
             OR r.firmware_name || ' ' || r.firmware_version = ?3)))";

impl Store {
    /// Records a submitted campaign, `queued`, with no runs.
    pub async fn create_campaign(
        &self,
        campaign: &NewCampaign<'_>,
    ) -> Result<CampaignId, StoreError> {
        Ok(self.create_campaign_with_runs(campaign, &[]).await?.0)
    }

    /// Records a submitted campaign, `queued`, and its planned runs (each run's `campaign_id`
    /// is ignored: it is the new campaign's), all or nothing: one transaction, so a failure
    /// (a full disk, a busy database) leaves no campaign without its runs, and no id is handed
    /// out for a row whose commit failed.
    pub async fn create_campaign_with_runs(
        &self,
        campaign: &NewCampaign<'_>,
        runs: &[NewRun<'_>],
    ) -> Result<(CampaignId, Vec<RunId>), StoreError> {
        let json = serde_json::to_string(campaign.spec)?;
        self.require_reserve()?;
        let dialect = self.dialect();
        in_write_tx!(self, |tx| {
            let id = sqlx::query_scalar::<_, i64>(sqlf!(
                self,
                "INSERT INTO campaigns (name, preset, spec, seed, created_at) \
                 VALUES (?1, ?2, ?3, ?4, {NOW}) RETURNING id"
            ))
            .bind(campaign.name)
            .bind(campaign.preset)
            .bind(&json)
            .bind(campaign.seed as i64)
            .fetch_one(&mut *tx)
            .await?;
            let ids = insert_runs!(dialect, &mut tx, id, runs);
            tx.commit().await?;
            Ok((id, ids))
        })
    }

    /// Moves a campaign to `status`: `running` stamps `started_at` (once), a terminal status
    /// `finished_at` and `error`. A terminal campaign never changes again (Invalid).
    pub async fn set_campaign_status(
        &self,
        id: CampaignId,
        status: CampaignStatus,
        error: Option<&str>,
    ) -> Result<(), StoreError> {
        let done = self
            .using_reserve(|| async {
                on_pool!(self, writer, |pool| Ok(sqlx::query(sqlf!(
            self,
            "UPDATE campaigns SET status = ?2, error = ?3, \
               started_at = CASE WHEN ?2 = 'running' THEN coalesce(started_at, {NOW}) ELSE started_at END, \
               finished_at = CASE WHEN ?2 IN ('completed', 'cancelled', 'failed') THEN {NOW} ELSE finished_at END \
             WHERE id = ?1 AND status NOT IN ('completed', 'cancelled', 'failed')"
        ))
        .bind(id)
        .bind(status.as_str())
        .bind(error)
        .execute(pool)
                .await?
                .rows_affected()))
            })
            .await?;
        if done == 1 {
            return Ok(());
        }
        match self.get_campaign(id).await? {
            None => Err(StoreError::NotFound {
                what: "campaign",
                id,
            }),
            // Already there (the queue settles a campaign when its last run ends).
            Some(c) if c.status == status => Ok(()),
            Some(c) => Err(invalid(
                "status",
                format!("campaign {id} is {} and cannot become {status}", c.status),
            )),
        }
    }

    /// Marks the campaign's runs that have not started as cancelled; returns how many.
    pub async fn cancel_queued_runs(&self, campaign_id: CampaignId) -> Result<u64, StoreError> {
        let done = self
            .using_reserve(|| async {
                on_pool!(self, writer, |pool| Ok(sqlx::query(sqlf!(
                    self,
                    "UPDATE runs SET status = 'cancelled', finished_at = {NOW} \
             WHERE campaign_id = ?1 AND status = 'queued'"
                ))
                .bind(campaign_id)
                .execute(pool)
                .await?
                .rows_affected()))
            })
            .await?;
        Ok(done)
    }

    pub async fn get_campaign(&self, id: CampaignId) -> Result<Option<CampaignRow>, StoreError> {
        let row = on_pool!(self, reader, |pool| {
            sqlx::query_as::<_, CampaignRaw>(sqlf!(self, "{CAMPAIGN_SELECT} WHERE c.id = ?1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        row.map(CampaignRaw::into_row).transpose()
    }

    /// Campaigns matching `filter`, newest first; `page` counts from 1.
    pub async fn list_campaigns(
        &self,
        filter: &CampaignFilter,
        page: u32,
        per_page: u32,
    ) -> Result<Page<CampaignRow>, StoreError> {
        if page == 0 {
            return Err(invalid("page", "pages count from 1"));
        }
        if !(1..=MAX_PER_PAGE).contains(&per_page) {
            return Err(invalid(
                "per_page",
                format!("must be 1..={MAX_PER_PAGE}, got {per_page}"),
            ));
        }
        let status = filter.status.map(CampaignStatus::as_str);
        let (total, rows) = on_pool!(self, reader, |pool| {
            let total = sqlx::query_scalar::<_, i64>(sqlf!(
                self,
                "SELECT count(*) FROM campaigns c{CAMPAIGN_FILTER}"
            ))
            .bind(status)
            .bind(filter.preset.as_deref())
            .bind(filter.firmware.as_deref())
            .fetch_one(pool)
            .await?;
            let rows = sqlx::query_as::<_, CampaignRaw>(sqlf!(
                self,
                "{CAMPAIGN_SELECT}{CAMPAIGN_FILTER} ORDER BY c.created_at DESC, c.id DESC LIMIT ?4 OFFSET ?5"
            ))
            .bind(status)
            .bind(filter.preset.as_deref())
            .bind(filter.firmware.as_deref())
            .bind(i64::from(per_page))
            .bind(i64::from(page - 1) * i64::from(per_page))
            .fetch_all(pool)
            .await?;
            (total, rows)
        });
        Ok(Page {
            items: rows
                .into_iter()
                .map(CampaignRaw::into_row)
                .collect::<Result<_, _>>()?,
            total: total as u64,
            page,
            per_page,
        })
    }

    /// Deletes a campaign and (cascade) its runs, metrics, verdicts and series. A running
    /// campaign cannot be deleted (Invalid): cancel it first.
    pub async fn delete_campaign(&self, id: CampaignId) -> Result<(), StoreError> {
        let Some(c) = self.get_campaign(id).await? else {
            return Err(StoreError::NotFound {
                what: "campaign",
                id,
            });
        };
        if c.status == CampaignStatus::Running {
            return Err(invalid("status", format!("campaign {id} is running")));
        }
        on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(self, "DELETE FROM campaigns WHERE id = ?1"))
                .bind(id)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(())
    }

    /// Plans a run of an existing campaign, `queued`.
    pub async fn create_run(&self, run: NewRun<'_>) -> Result<RunId, StoreError> {
        let dialect = self.dialect();
        in_write_tx!(self, |tx| {
            let id = insert_run!(dialect, &mut tx, &run)?;
            tx.commit().await?;
            Ok(id)
        })
    }

    /// `queued` -> `running`, stamping `started_at`.
    pub async fn mark_run_running(&self, id: RunId) -> Result<(), StoreError> {
        // A spent reserve means the disk is full: start nothing new.
        self.require_reserve()?;
        let done = on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE runs SET status = 'running', started_at = {NOW} \
                 WHERE id = ?1 AND status = 'queued'"
            ))
            .bind(id)
            .execute(pool)
            .await?
            .rows_affected()
        });
        self.transition_checked(id, done, RunStatus::Running).await
    }

    async fn transition_checked(
        &self,
        id: RunId,
        affected: u64,
        to: RunStatus,
    ) -> Result<(), StoreError> {
        if affected == 1 {
            return Ok(());
        }
        let status: Option<String> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(self, "SELECT status FROM runs WHERE id = ?1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        match status {
            None => Err(StoreError::NotFound { what: "run", id }),
            Some(s) => Err(invalid(
                "status",
                format!("run {id} is {s} and cannot become {to}"),
            )),
        }
    }

    pub async fn get_run(&self, id: RunId) -> Result<Option<RunRow>, StoreError> {
        let row = on_pool!(self, reader, |pool| {
            sqlx::query_as::<_, RunRaw>(sqlf!(self, "{RUN_SELECT} WHERE id = ?1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        row.map(RunRaw::into_row).transpose()
    }

    /// A campaign's runs in plan order (NotFound for an unknown campaign).
    pub async fn list_runs(&self, campaign_id: CampaignId) -> Result<Vec<RunRow>, StoreError> {
        let rows = on_pool!(self, reader, |pool| {
            sqlx::query_as::<_, RunRaw>(sqlf!(
                self,
                "{RUN_SELECT} WHERE campaign_id = ?1 ORDER BY ordinal"
            ))
            .bind(campaign_id)
            .fetch_all(pool)
            .await?
        });
        if rows.is_empty() && self.get_campaign(campaign_id).await?.is_none() {
            return Err(StoreError::NotFound {
                what: "campaign",
                id: campaign_id,
            });
        }
        rows.into_iter().map(RunRaw::into_row).collect()
    }

    /// The scalar metrics of a run (`run_metrics` rows), by name.
    pub async fn run_metrics(&self, id: RunId) -> Result<BTreeMap<String, f64>, StoreError> {
        self.require_run(id).await?;
        let rows: Vec<(String, f64)> = on_pool!(self, reader, |pool| {
            sqlx::query_as(sqlf!(
                self,
                "SELECT name, value FROM run_metrics WHERE run_id = ?1"
            ))
            .bind(id)
            .fetch_all(pool)
            .await?
        });
        Ok(rows.into_iter().collect())
    }

    /// The criteria verdicts of a run, in the spec's order.
    pub async fn run_verdicts(&self, id: RunId) -> Result<Vec<VerdictRecord>, StoreError> {
        self.require_run(id).await?;
        #[allow(clippy::type_complexity)]
        let rows: Vec<(
            String,
            String,
            f64,
            Option<f64>,
            bool,
            Option<String>,
            String,
            Option<f64>,
        )> = on_pool!(self, reader, |pool| {
            sqlx::query_as(sqlf!(
                self,
                "SELECT metric, op, \"limit\", value, passed, \"window\", message, robustness \
                 FROM verdicts WHERE run_id = ?1 ORDER BY idx"
            ))
            .bind(id)
            .fetch_all(pool)
            .await?
        });
        rows.into_iter()
            .map(
                |(metric, op, limit, value, passed, window, message, robustness)| {
                    let window: Option<Value> =
                        window.map(|w| serde_json::from_str(&w)).transpose()?;
                    Ok(VerdictRecord {
                        metric,
                        op,
                        limit,
                        value,
                        passed,
                        robustness,
                        window,
                        message,
                    })
                },
            )
            .collect()
    }

    async fn require_run(&self, id: RunId) -> Result<(), StoreError> {
        let found: Option<i64> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(self, "SELECT id FROM runs WHERE id = ?1"))
                .bind(id)
                .fetch_optional(pool)
                .await?
        });
        found
            .map(|_| ())
            .ok_or(StoreError::NotFound { what: "run", id })
    }

    /// SQLite's `PRAGMA integrity_check`: `Ok(())` when the file is sound, else the problems
    /// found. PostgreSQL keeps its own checks (and checksums); there this is `Ok(())`.
    pub async fn integrity_check(&self) -> Result<(), StoreError> {
        let Some(pool) = self.sqlite_pool() else {
            return Ok(());
        };
        let lines: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_all(pool)
            .await?;
        if lines == ["ok"] {
            Ok(())
        } else {
            Err(StoreError::Corrupt(lines.join("; ")))
        }
    }
}

struct EncodedChunk {
    channel: &'static str,
    index: usize,
    first_sample: usize,
    n_samples: usize,
    t_first: f64,
    t_last: f64,
    encoding: &'static str,
    data: Vec<u8>,
}

/// Inserts one planned run in `$tx`, a write transaction of a backend whose dialect is
/// `$dialect` (see [`Store::create_run`]); a `Result` with the run's id.
macro_rules! insert_run {
    ($dialect:expr, $tx:expr, $run:expr) => {
        async {
            let run: &NewRun<'_> = $run;
            let values = serde_json::to_string(run.sweep_values)?;
            let spec = serde_json::to_string(run.run_spec)?;
            let requires = serde_json::to_string(&run.route.requires)?;
            let sql = $dialect.translate(
                "INSERT INTO runs (campaign_id, ordinal, label, sweep_values, run_spec, seed, link, \
                   requires, device, exclusive, lockstep) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11) RETURNING id",
            );
            let result = sqlx::query_scalar::<_, i64>(sqlx::AssertSqlSafe(sql))
                .bind(run.campaign_id)
                .bind(i64::from(run.ordinal))
                .bind(run.label)
                .bind(values)
                .bind(spec)
                .bind(run.seed as i64)
                .bind(run.link)
                .bind(requires)
                .bind(run.route.device.as_deref())
                .bind(run.route.exclusive)
                .bind(run.route.lockstep)
                .fetch_one(&mut **$tx)
                .await;
            match result {
                Ok(id) => Ok::<RunId, StoreError>(id),
                Err(sqlx::Error::Database(e)) if e.is_foreign_key_violation() => {
                    Err(StoreError::NotFound {
                        what: "campaign",
                        id: run.campaign_id,
                    })
                }
                Err(sqlx::Error::Database(e)) if e.is_unique_violation() => Err(invalid(
                    "ordinal",
                    format!(
                        "campaign {} already has a run {}",
                        run.campaign_id, run.ordinal
                    ),
                )),
                Err(e) => Err(e.into()),
            }
        }
        .await
    };
}
use insert_run;

/// Inserts `$runs` (planned runs) as runs of campaign `$campaign` in `$tx` (see
/// [`insert_run!`]); their ids, in order, or the first error (`?`, in the caller).
macro_rules! insert_runs {
    ($dialect:expr, $tx:expr, $campaign:expr, $runs:expr) => {{
        let runs: &[NewRun<'_>] = $runs;
        let mut ids = Vec::with_capacity(runs.len());
        for run in runs {
            let run = NewRun {
                campaign_id: $campaign,
                ..*run
            };
            ids.push(insert_run!($dialect, $tx, &run)?);
        }
        ids
    }};
}
use insert_runs;

// After `insert_run!`, which it uses (a macro is in scope only below its definition).
mod search;
pub use search::{SearchEvaluation, SearchHold};
