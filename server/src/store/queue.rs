//! The queue, in the database: every worker (a server's own, or a rig agent's) claims its next
//! run here, under a lease it renews, so any number of replicas and agents share one queue
//! with no coordinator of their own.
//!
//! - **Claim:** the oldest queued run the claimer may take (its tags, its serial devices,
//!   whether it can give the run the rig to itself), in one write transaction: `FOR UPDATE
//!   SKIP LOCKED` on PostgreSQL (concurrent claimers skip each other's rows instead of waiting),
//!   SQLite's single writer otherwise. Runs go in campaign order; a run that needs the rig to
//!   itself is waited for rather than overtaken, so it is not starved by a stream of lockstep
//!   runs behind it.
//! - **Lease:** a claimed run is `running` with `lease_owner` and `lease_expires_ms` (by the
//!   database's clock). Its holder renews it; only the holder may report on it.
//! - **Expiry:** a lease that lapses means its holder died. A lockstep run is deterministic,
//!   so it goes back in the queue (its partial series dropped when it is claimed again), up to
//!   a number of attempts; a real-time or serial run cannot be replayed as it was, so it ends
//!   `interrupted` with its data so far.
//! - **Settling:** a campaign of runs ends (`completed`, or `cancelled` if cancel was asked)
//!   once none of its runs is queued or running, whoever finished the last one. A search is
//!   between batches whenever that is so: only its driver ends it (see [`super::search`]).

use super::sql::{FOR_UPDATE, NOW_MS};
use super::*;

/// Queued runs one claim looks at: runs none of the claimer's kind may take (tags it lacks)
/// are passed over, so a few hundred of them ahead do not block it.
const CLAIM_WINDOW: i64 = 256;

/// Who is claiming, and what it can run.
#[derive(Debug, Clone)]
pub struct Claimer<'a> {
    /// The lease holder's identity: `replica:ID` or `agent:NAME:SESSION`.
    pub owner: &'a str,
    /// What the run records as its rig: `local` or the agent's name.
    pub rig: &'a str,
    pub tags: &'a [String],
    /// Serial devices it owns, by name.
    pub devices: &'a [String],
    /// Whether it can give a run the rig to itself now (it is idle).
    pub exclusive_ok: bool,
    pub lease_ms: i64,
}

/// The one routing rule, for claims and for saying why a run waits: a rig with `tags` and the
/// serial `devices` may take a run that requires `requires` and `device` when it has every tag
/// and the device.
pub fn rig_may_take(
    tags: &[String],
    devices: &[String],
    requires: &[String],
    device: Option<&str>,
) -> bool {
    requires.iter().all(|t| tags.contains(t))
        && device.is_none_or(|d| devices.iter().any(|own| own == d))
}

impl Claimer<'_> {
    fn may_take(&self, requires: &[String], device: Option<&str>) -> bool {
        rig_may_take(self.tags, self.devices, requires, device)
    }
}

/// A run handed to a claimer.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClaimedRun {
    pub id: RunId,
    pub campaign_id: CampaignId,
    pub ordinal: u32,
    pub label: String,
    pub run_spec: Value,
    /// 1 the first time; more when an earlier holder died.
    pub attempts: u32,
    pub exclusive: bool,
}

/// What a lease renewal found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Renewal {
    pub held: bool,
    pub cancelled: bool,
}

/// What lapsed leases became.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Expired {
    pub requeued: Vec<RunId>,
    pub interrupted: Vec<RunId>,
    pub given_up: Vec<RunId>,
}

#[derive(sqlx::FromRow)]
struct Candidate {
    id: i64,
    requires: String,
    device: Option<String>,
    exclusive: bool,
}

#[derive(sqlx::FromRow)]
struct ClaimedRaw {
    campaign_id: i64,
    ordinal: i64,
    label: String,
    run_spec: String,
    attempts: i64,
    exclusive: bool,
}

#[derive(sqlx::FromRow)]
struct LapsedRaw {
    id: i64,
    lockstep: bool,
    attempts: i64,
    rig: Option<String>,
}

impl Store {
    /// Claims the next run `claimer` may take, if any (see the module doc).
    pub async fn claim_run(&self, claimer: &Claimer<'_>) -> Result<Option<ClaimedRun>, StoreError> {
        // A spent reserve means the disk is full: start nothing new.
        self.require_reserve()?;
        in_write_tx!(self, |tx| {
            let candidates: Vec<Candidate> = sqlx::query_as(sqlf!(
                self,
                "SELECT id, requires, device, exclusive FROM runs WHERE status = 'queued' \
                 ORDER BY campaign_id, ordinal LIMIT ?1{FOR_UPDATE}"
            ))
            .bind(CLAIM_WINDOW)
            .fetch_all(&mut *tx)
            .await?;
            let mut chosen = None;
            for c in candidates {
                let requires: Vec<String> = serde_json::from_str(&c.requires)?;
                if !claimer.may_take(&requires, c.device.as_deref()) {
                    continue;
                }
                if c.exclusive && !claimer.exclusive_ok {
                    // Wait for the rig to be free rather than overtake it.
                    break;
                }
                chosen = Some(c.id);
                break;
            }
            let Some(id) = chosen else {
                tx.rollback().await?;
                return Ok(None);
            };
            let raw: ClaimedRaw = sqlx::query_as(sqlf!(
                self,
                "UPDATE runs SET status = 'running', lease_owner = ?2, \
                   lease_expires_ms = {NOW_MS} + ?3, attempts = attempts + 1, rig = ?4, \
                   error = NULL, started_at = {NOW} \
                 WHERE id = ?1 AND status = 'queued' \
                 RETURNING campaign_id, ordinal, label, run_spec, attempts, exclusive"
            ))
            .bind(id)
            .bind(claimer.owner)
            .bind(claimer.lease_ms)
            .bind(claimer.rig)
            .fetch_one(&mut *tx)
            .await?;
            if raw.attempts > 1 {
                // Run again from the start: the earlier holder's partial series goes.
                sqlx::query(sqlf!(self, "DELETE FROM series_chunks WHERE run_id = ?1"))
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET status = 'running', started_at = coalesce(started_at, {NOW}) \
                 WHERE id = ?1 AND status = 'queued'"
            ))
            .bind(raw.campaign_id)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(Some(ClaimedRun {
                id,
                campaign_id: raw.campaign_id,
                ordinal: raw.ordinal as u32,
                label: raw.label,
                run_spec: serde_json::from_str(&raw.run_spec)?,
                attempts: raw.attempts as u32,
                exclusive: raw.exclusive,
            }))
        })
    }

    /// Extends `owner`'s lease on run `id` by `lease_ms`. Not `held` when it no longer holds it
    /// (it lapsed and the run went to someone else, or the run ended); `cancelled` when the
    /// run's campaign was cancelled meanwhile.
    pub async fn renew_lease(
        &self,
        id: RunId,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Renewal, StoreError> {
        let (done, cancelled) = on_pool!(self, writer, |pool| {
            let done = sqlx::query(sqlf!(
                self,
                "UPDATE runs SET lease_expires_ms = {NOW_MS} + ?3 \
                 WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'"
            ))
            .bind(id)
            .bind(owner)
            .bind(lease_ms)
            .execute(pool)
            .await?
            .rows_affected();
            let cancelled: Option<i64> = sqlx::query_scalar(sqlf!(
                self,
                "SELECT c.id FROM runs r JOIN campaigns c ON c.id = r.campaign_id \
                 WHERE r.id = ?1 AND c.cancelled_at IS NOT NULL"
            ))
            .bind(id)
            .fetch_optional(pool)
            .await?;
            (done, cancelled.is_some())
        });
        Ok(Renewal {
            held: done == 1,
            cancelled,
        })
    }

    /// Whether `owner` holds run `id`'s lease (and the run is running).
    pub async fn holds_lease(&self, id: RunId, owner: &str) -> Result<bool, StoreError> {
        let found: Option<i64> = on_pool!(self, writer, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM runs WHERE id = ?1 AND lease_owner = ?2 AND status = 'running'"
            ))
            .bind(id)
            .bind(owner)
            .fetch_optional(pool)
            .await?
        });
        Ok(found.is_some())
    }

    /// Puts a lockstep run `owner` holds back in the queue (its holder is shutting down); the
    /// next claim runs it again from the start. Only a lockstep run: a real-time run stopped
    /// midway is stored `interrupted` instead.
    pub async fn release_run(&self, id: RunId, owner: &str) -> Result<(), StoreError> {
        on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE runs SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL, \
                   error = 'its rig shut down before it finished; queued again' \
                 WHERE id = ?1 AND lease_owner = ?2 AND status = 'running' AND lockstep"
            ))
            .bind(id)
            .bind(owner)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// Whether run `id` has ended with `owner` as its last lease holder (a resent end).
    pub async fn ended_by(&self, id: RunId, owner: &str) -> Result<bool, StoreError> {
        let found: Option<i64> = on_pool!(self, writer, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM runs WHERE id = ?1 AND lease_owner = ?2 \
                   AND status NOT IN ('queued', 'running')"
            ))
            .bind(id)
            .bind(owner)
            .fetch_optional(pool)
            .await?
        });
        Ok(found.is_some())
    }

    /// Handles every lapsed lease (see the module doc): a lockstep run with fewer than
    /// `max_attempts` goes back in the queue, one with that many ends `error`, a real-time or
    /// serial run ends `interrupted`. Then settles the campaigns that are done.
    pub async fn expire_leases(&self, max_attempts: u32) -> Result<Expired, StoreError> {
        // Looked for with a read first: every replica does this twice a second, and a write
        // transaction each time would take SQLite's write lock for nothing.
        let any: Option<i64> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM runs WHERE status = 'running' AND lease_expires_ms < {NOW_MS} \
                 LIMIT 1"
            ))
            .fetch_optional(pool)
            .await?
        });
        if any.is_none() {
            return Ok(Expired::default());
        }
        let expired = in_write_tx!(self, |tx| {
            let lapsed: Vec<LapsedRaw> = sqlx::query_as(sqlf!(
                self,
                "SELECT id, lockstep, attempts, rig FROM runs \
                 WHERE status = 'running' AND lease_expires_ms < {NOW_MS}{FOR_UPDATE}"
            ))
            .fetch_all(&mut *tx)
            .await?;
            let mut out = Expired::default();
            for run in lapsed {
                let rig = run.rig.as_deref().unwrap_or("its rig");
                let (status, error) = if run.lockstep && run.attempts < i64::from(max_attempts) {
                    out.requeued.push(run.id);
                    (
                        "queued",
                        format!("{rig} stopped renewing its lease; queued again"),
                    )
                } else if run.lockstep {
                    out.given_up.push(run.id);
                    (
                        "error",
                        format!(
                            "{rig} stopped renewing its lease; given up after {} attempts",
                            run.attempts
                        ),
                    )
                } else {
                    out.interrupted.push(run.id);
                    (
                        "interrupted",
                        format!(
                            "{rig} stopped renewing its lease: a real-time or serial run cannot \
                             be replayed as it ran; its data so far is kept"
                        ),
                    )
                };
                sqlx::query(sqlf!(
                    self,
                    "UPDATE runs SET status = ?2, error = ?3, lease_owner = NULL, \
                       lease_expires_ms = NULL, \
                       finished_at = CASE WHEN ?2 = 'queued' THEN NULL ELSE {NOW} END \
                     WHERE id = ?1 AND status = 'running'"
                ))
                .bind(run.id)
                .bind(status)
                .bind(error)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            Ok::<_, StoreError>(out)
        })?;
        self.settle_campaigns().await?;
        Ok(expired)
    }

    /// Ends every campaign none of whose runs is queued or running (see the module doc).
    pub async fn settle_campaigns(&self) -> Result<u64, StoreError> {
        Ok(on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET \
                   status = CASE WHEN cancelled_at IS NOT NULL THEN 'cancelled' ELSE 'completed' END, \
                   started_at = coalesce(started_at, {NOW}), finished_at = {NOW} \
                 WHERE status IN ('queued', 'running') AND kind = 'runs' \
                   AND EXISTS (SELECT 1 FROM runs r WHERE r.campaign_id = campaigns.id) \
                   AND NOT EXISTS (SELECT 1 FROM runs r WHERE r.campaign_id = campaigns.id \
                                   AND r.status IN ('queued', 'running'))"
            ))
                .execute(pool)
                .await?
                .rows_affected()
        }))
    }

    /// Cancel: no queued run of campaign `id` starts anywhere (they become `cancelled`), the
    /// runs in progress finish, and the campaign ends `cancelled` once they have. Returns how
    /// many queued runs were cancelled. A campaign already over is left as it is (Invalid).
    pub async fn cancel_campaign(&self, id: CampaignId) -> Result<u64, StoreError> {
        let cancelled = in_write_tx!(self, |tx| {
            let marked = sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET cancelled_at = coalesce(cancelled_at, {NOW}) \
                 WHERE id = ?1 AND status IN ('queued', 'running')"
            ))
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if marked != 1 {
                tx.rollback().await?;
                return match self.get_campaign(id).await? {
                    None => Err(StoreError::NotFound {
                        what: "campaign",
                        id,
                    }),
                    Some(c) => Err(invalid(
                        "status",
                        format!("campaign {id} is {} and cannot be cancelled", c.status),
                    )),
                };
            }
            let runs = sqlx::query(sqlf!(
                self,
                "UPDATE runs SET status = 'cancelled', finished_at = {NOW} \
                 WHERE campaign_id = ?1 AND status = 'queued'"
            ))
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            tx.commit().await?;
            Ok::<_, StoreError>(runs)
        })?;
        self.settle_campaigns().await?;
        Ok(cancelled)
    }

    /// On start, what a crash left: runs `running` with no lease (from before the queue had
    /// leases) become `interrupted`. On SQLite, whose file one server serves, the leases the
    /// server's earlier life held are lapsed now (its workers died with it) rather than waited
    /// for; an agent's are left to lapse on their own, since the agent may still be running its
    /// run and will report it. Returns how many runs were marked.
    pub async fn recover_interrupted(&self) -> Result<u64, StoreError> {
        let marked = on_pool!(self, writer, |pool| {
            let legacy = sqlx::query(sqlf!(
                self,
                "UPDATE runs SET status = 'interrupted', error = 'interrupted', finished_at = {NOW} \
                 WHERE status = 'running' AND lease_owner IS NULL"
            ))
            .execute(pool)
            .await?
            .rows_affected();
            if self.dialect() == Dialect::Sqlite {
                sqlx::query(sqlf!(
                    self,
                    "UPDATE runs SET lease_expires_ms = 0 \
                     WHERE status = 'running' AND lease_owner LIKE 'replica:%'"
                ))
                .execute(pool)
                .await?;
            }
            legacy
        });
        self.settle_campaigns().await?;
        Ok(marked)
    }
}
