//! A search campaign's own records. A search has no plan of runs: whoever drives it (a
//! replica's [`crate::runner`]) creates its runs batch by batch as the search asks for them,
//! reads back their robustness, and ends the campaign itself. So that a replica dying
//! mid-search strands nothing, the driver holds the campaign under a lease it renews (by the
//! database's clock, like a run's); a lapsed one is claimed by the next replica, which replays
//! the seeded search over the runs already stored.
//!
//! Evaluation `k` of a search is its run of ordinal `k`: the unique `(campaign_id, ordinal)`
//! index makes a second driver that got there first an error, never a duplicate run.

use super::sql::{FOR_UPDATE, NOW_MS};
use super::*;

/// One stored evaluation of a search: its run and what it gave.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchEvaluation {
    pub ordinal: u32,
    pub run: RunId,
    pub status: RunStatus,
    pub sweep_values: Vec<(String, f64)>,
    /// Its stored metric `robustness` (none until it completed with a verdict).
    pub robustness: Option<f64>,
    pub error: Option<String>,
}

#[derive(sqlx::FromRow)]
struct EvaluationRaw {
    id: i64,
    ordinal: i64,
    status: String,
    sweep_values: String,
    error: Option<String>,
    robustness: Option<f64>,
}

/// What a driver's look at its search found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SearchHold {
    /// It still holds the lease (no other replica took the search over).
    pub held: bool,
    /// Cancel was asked for.
    pub cancelled: bool,
}

impl Store {
    /// Records a search campaign, `queued`, with no runs yet and `state` as its progress.
    pub async fn create_search_campaign(
        &self,
        campaign: &NewCampaign<'_>,
        state: &Value,
    ) -> Result<CampaignId, StoreError> {
        let spec = serde_json::to_string(campaign.spec)?;
        let state = serde_json::to_string(state)?;
        self.require_reserve()?;
        Ok(on_pool!(self, writer, |pool| {
            sqlx::query_scalar::<_, i64>(sqlf!(
                self,
                "INSERT INTO campaigns (name, preset, spec, seed, created_at, kind, search_state) \
                 VALUES (?1, ?2, ?3, ?4, {NOW}, 'search', ?5) RETURNING id"
            ))
            .bind(campaign.name)
            .bind(campaign.preset)
            .bind(&spec)
            .bind(campaign.seed as i64)
            .bind(&state)
            .fetch_one(pool)
            .await?
        }))
    }

    /// Takes the oldest search that is not over and that no live driver holds (never driven,
    /// or its driver's lease lapsed), for `owner`, under a lease of `lease_ms`; it is then
    /// `running`.
    pub async fn claim_search(
        &self,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Option<CampaignId>, StoreError> {
        // Every replica looks twice a second: a read first, so that no search to take costs
        // no write transaction (SQLite's one writer is the runs' and the API's).
        let any: Option<i64> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM campaigns WHERE kind = 'search' \
                   AND status IN ('queued', 'running') \
                   AND (driver_expires_ms IS NULL OR driver_expires_ms < {NOW_MS}) LIMIT 1"
            ))
            .fetch_optional(pool)
            .await?
        });
        if any.is_none() {
            return Ok(None);
        }
        in_write_tx!(self, |tx| {
            let id: Option<i64> = sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM campaigns WHERE kind = 'search' \
                   AND status IN ('queued', 'running') \
                   AND (driver_expires_ms IS NULL OR driver_expires_ms < {NOW_MS}) \
                 ORDER BY id LIMIT 1{FOR_UPDATE}"
            ))
            .fetch_optional(&mut *tx)
            .await?;
            let Some(id) = id else {
                tx.rollback().await?;
                return Ok(None);
            };
            sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET driver = ?2, driver_expires_ms = {NOW_MS} + ?3, \
                   status = 'running', started_at = coalesce(started_at, {NOW}) \
                 WHERE id = ?1"
            ))
            .bind(id)
            .bind(owner)
            .bind(lease_ms)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(Some(id))
        })
    }

    /// Renews `owner`'s lease on search `id` and says whether it still holds it and whether
    /// cancel was asked for.
    pub async fn renew_search(
        &self,
        id: CampaignId,
        owner: &str,
        lease_ms: i64,
    ) -> Result<SearchHold, StoreError> {
        let (held, cancelled) = on_pool!(self, writer, |pool| {
            let held = sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET driver_expires_ms = {NOW_MS} + ?3 \
                 WHERE id = ?1 AND driver = ?2 AND status IN ('queued', 'running')"
            ))
            .bind(id)
            .bind(owner)
            .bind(lease_ms)
            .execute(pool)
            .await?
            .rows_affected();
            let cancelled: Option<i64> = sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM campaigns WHERE id = ?1 AND cancelled_at IS NOT NULL"
            ))
            .bind(id)
            .fetch_optional(pool)
            .await?;
            (held == 1, cancelled.is_some())
        });
        Ok(SearchHold { held, cancelled })
    }

    /// Gives search `id` up without ending it (this replica is shutting down): the next
    /// replica to look takes it over at once instead of after the lease.
    pub async fn release_search(&self, id: CampaignId, owner: &str) -> Result<(), StoreError> {
        on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET driver = NULL, driver_expires_ms = NULL \
                 WHERE id = ?1 AND driver = ?2"
            ))
            .bind(id)
            .bind(owner)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// A search's progress or report (`search_state`); none for a campaign of runs.
    pub async fn search_state(&self, id: CampaignId) -> Result<Option<Value>, StoreError> {
        let text: Option<Option<String>> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT search_state FROM campaigns WHERE id = ?1"
            ))
            .bind(id)
            .fetch_optional(pool)
            .await?
        });
        match text {
            None => Err(StoreError::NotFound {
                what: "campaign",
                id,
            }),
            Some(t) => Ok(t.map(|t| serde_json::from_str(&t)).transpose()?),
        }
    }

    /// Stores search `id`'s progress, if `owner` still drives it (returns whether it did).
    pub async fn save_search_state(
        &self,
        id: CampaignId,
        owner: &str,
        state: &Value,
    ) -> Result<bool, StoreError> {
        let state = serde_json::to_string(state)?;
        Ok(on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE campaigns SET search_state = ?3 \
                 WHERE id = ?1 AND driver = ?2 AND status IN ('queued', 'running')"
            ))
            .bind(id)
            .bind(owner)
            .bind(&state)
            .execute(pool)
            .await?
            .rows_affected()
                == 1
        }))
    }

    /// Queues a batch of search `id`'s evaluations, in one transaction, if `owner` still drives
    /// it and no cancel was asked for (Invalid `status` otherwise: nothing is queued).
    pub async fn add_search_runs(
        &self,
        id: CampaignId,
        owner: &str,
        runs: &[NewRun<'_>],
    ) -> Result<Vec<RunId>, StoreError> {
        self.require_reserve()?;
        let dialect = self.dialect();
        in_write_tx!(self, |tx| {
            let live: Option<i64> = sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM campaigns WHERE id = ?1 AND driver = ?2 \
                   AND status IN ('queued', 'running') AND cancelled_at IS NULL{FOR_UPDATE}"
            ))
            .bind(id)
            .bind(owner)
            .fetch_optional(&mut *tx)
            .await?;
            if live.is_none() {
                tx.rollback().await?;
                return Err(invalid(
                    "status",
                    format!("search {id} is cancelled, over, or driven by another server"),
                ));
            }
            let ids = insert_runs!(dialect, &mut tx, id, runs);
            tx.commit().await?;
            Ok(ids)
        })
    }

    /// Search `id`'s evaluations of ordinals `from..to` that are stored, in order.
    pub async fn search_evaluations(
        &self,
        id: CampaignId,
        from: u32,
        to: u32,
    ) -> Result<Vec<SearchEvaluation>, StoreError> {
        let rows: Vec<EvaluationRaw> = on_pool!(self, reader, |pool| {
            sqlx::query_as(sqlf!(
                self,
                "SELECT r.id, r.ordinal, r.status, r.sweep_values, r.error, m.value AS robustness \
                 FROM runs r LEFT JOIN run_metrics m ON m.run_id = r.id AND m.name = 'robustness' \
                 WHERE r.campaign_id = ?1 AND r.ordinal >= ?2 AND r.ordinal < ?3 \
                 ORDER BY r.ordinal"
            ))
            .bind(id)
            .bind(i64::from(from))
            .bind(i64::from(to))
            .fetch_all(pool)
            .await?
        });
        rows.into_iter()
            .map(|r| {
                Ok(SearchEvaluation {
                    ordinal: r.ordinal as u32,
                    run: r.id,
                    status: r
                        .status
                        .parse()
                        .map_err(|_| StoreError::Corrupt(format!("run status {:?}", r.status)))?,
                    sweep_values: serde_json::from_str(&r.sweep_values)?,
                    robustness: r.robustness,
                    error: r.error,
                })
            })
            .collect()
    }

    /// Ends search `id` as `status` (completed, cancelled or failed) with its report or last
    /// progress as `state`, if `owner` drives it; the runs it left queued are cancelled with
    /// it. Returns whether it did.
    pub async fn finish_search(
        &self,
        id: CampaignId,
        owner: &str,
        status: CampaignStatus,
        state: &Value,
        error: Option<&str>,
    ) -> Result<bool, StoreError> {
        if !status.is_terminal() {
            return Err(invalid("status", format!("{status} does not end a search")));
        }
        let state = serde_json::to_string(state)?;
        self.using_reserve(|| async {
            in_write_tx!(self, |tx| {
                let done = sqlx::query(sqlf!(
                    self,
                    "UPDATE campaigns SET status = ?3, search_state = ?4, error = ?5, \
                       driver = NULL, driver_expires_ms = NULL, finished_at = {NOW}, \
                       started_at = coalesce(started_at, {NOW}) \
                     WHERE id = ?1 AND driver = ?2 AND status IN ('queued', 'running')"
                ))
                .bind(id)
                .bind(owner)
                .bind(status.as_str())
                .bind(&state)
                .bind(error)
                .execute(&mut *tx)
                .await?
                .rows_affected();
                if done == 1 {
                    sqlx::query(sqlf!(
                        self,
                        "UPDATE runs SET status = 'cancelled', finished_at = {NOW} \
                         WHERE campaign_id = ?1 AND status = 'queued'"
                    ))
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                }
                tx.commit().await?;
                Ok::<_, StoreError>(done == 1)
            })
        })
        .await
    }
}
