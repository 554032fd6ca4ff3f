//! A run's end: its result in one transaction, or the error that says why there is none.

use super::*;

impl Store {
    /// Stores a run's end in one transaction: the run row (status, verdict, firmware, JSON
    /// documents), one `run_metrics` row per metric value and the verdict rows. Its series
    /// went in before, chunk by chunk ([`Store::append_chunk`]). Only a queued or running run
    /// can finish: a stored result is never rewritten (Invalid).
    pub async fn finish_run(&self, id: RunId, record: &RunRecord) -> Result<(), StoreError> {
        self.finish_run_as(id, None, record).await
    }

    /// [`Store::finish_run`] for the holder of the run's lease: with `owner` set, a run whose
    /// lease `owner` does not hold (it lapsed and went to another rig) is not touched
    /// (Invalid), so a rig that was given up on cannot overwrite the run's new life.
    pub async fn finish_run_as(
        &self,
        id: RunId,
        owner: Option<&str>,
        record: &RunRecord,
    ) -> Result<(), StoreError> {
        let status = record.status;
        if !matches!(
            status,
            RunStatus::Completed | RunStatus::LinkLost | RunStatus::Interrupted
        ) {
            return Err(invalid(
                "status",
                format!(
                    "a run with a result ends completed, link_lost or interrupted, not {status}"
                ),
            ));
        }
        in_write_tx!(self, |tx| {
            let done = sqlx::query(sqlf!(
            self,
            "UPDATE runs SET status = ?2, verdict = ?3, \"end\" = ?4, link = ?5, \
               firmware_name = ?6, firmware_version = ?7, firmware_capabilities = ?8, \
               protocol_version = ?9, metrics = ?10, timing = ?11, realtime = ?12, dut_reports = ?13, \
               error = ?14, invalid = ?15, budget = ?16, host = ?17, \
               started_at = coalesce(started_at, {NOW}), finished_at = {NOW} \
             WHERE id = ?1 AND status IN ('queued', 'running') \
               AND (?18 IS NULL OR lease_owner = ?18)"
        ))
        .bind(id)
        .bind(status.as_str())
        .bind(if record.passed { "pass" } else { "fail" })
        .bind(serde_json::to_string(&record.end)?)
        .bind(&record.link)
        .bind(&record.firmware.name)
        .bind(&record.firmware.version)
        .bind(i64::from(record.firmware.capabilities))
        .bind(i64::from(record.firmware.protocol_version))
        .bind(serde_json::to_string(&record.metrics)?)
        .bind(serde_json::to_string(&record.timing)?)
        .bind(json_text(&record.realtime)?)
        .bind(serde_json::to_string(&record.dut_reports)?)
        .bind(record.error.as_deref())
        .bind(record.invalid.as_deref())
        .bind(json_text(&record.budget)?)
        .bind(json_text(&record.host)?)
        .bind(owner)
        .execute(&mut *tx)
        .await?;
            if done.rows_affected() != 1 {
                tx.rollback().await?;
                return self.transition_checked(id, 0, status).await;
            }

            // One statement each for the metrics and the verdicts (see `series::insert_chunks` for
            // why round trips count here).
            let metrics = &record.metric_values;
            if !metrics.is_empty() {
                sqlx::QueryBuilder::<DB>::new("INSERT INTO run_metrics (run_id, name, value) ")
                    .push_values(metrics, |mut row, (name, value)| {
                        row.push_bind(id).push_bind(name.as_str()).push_bind(*value);
                    })
                    .build()
                    .execute(&mut *tx)
                    .await?;
            }
            let windows = record
                .verdicts
                .iter()
                .map(|v| v.window.as_ref().map(serde_json::to_string).transpose())
                .collect::<Result<Vec<_>, _>>()?;
            let verdicts: Vec<_> = record.verdicts.iter().zip(windows).enumerate().collect();
            // A spec may hold any number of criteria: batches stay far below SQLite's 32766
            // parameters.
            for batch in verdicts.chunks(series::ROWS_PER_INSERT) {
                sqlx::QueryBuilder::<DB>::new(
                "INSERT INTO verdicts (run_id, idx, metric, op, \"limit\", value, passed, \"window\", \
                 message, robustness) ",
            )
            .push_values(batch, |mut row, (idx, (v, window))| {
                row.push_bind(id)
                    .push_bind(*idx as i64)
                    .push_bind(v.metric.as_str())
                    .push_bind(v.op.as_str())
                    .push_bind(v.limit)
                    .push_bind(v.value)
                    .push_bind(v.passed)
                    .push_bind(window.as_deref())
                    .push_bind(v.message.as_str())
                    .push_bind(v.robustness);
            })
            .build()
            .execute(&mut *tx)
            .await?;
            }
            tx.commit().await?;
            self.checkpoint_in_background();
            self.settle_after_end(id).await;
            Ok(())
        })
    }

    /// A run that could not be carried out (no DUT, refused handshake, ...): `error`, no data.
    pub async fn fail_run(&self, id: RunId, error: &str) -> Result<(), StoreError> {
        self.fail_run_as(id, None, error).await
    }

    /// [`Store::fail_run`] for the holder of the run's lease (see [`Store::finish_run_as`]).
    pub async fn fail_run_as(
        &self,
        id: RunId,
        owner: Option<&str>,
        error: &str,
    ) -> Result<(), StoreError> {
        let done = self
            .using_reserve(|| async {
                on_pool!(self, writer, |pool| Ok(sqlx::query(sqlf!(
                    self,
                    "UPDATE runs SET status = 'error', error = ?2, finished_at = {NOW} \
             WHERE id = ?1 AND status IN ('queued', 'running') \
               AND (?3 IS NULL OR lease_owner = ?3)"
                ))
                .bind(id)
                .bind(error)
                .bind(owner)
                .execute(pool)
                .await?
                .rows_affected()))
            })
            .await?;
        self.transition_checked(id, done, RunStatus::Error).await?;
        self.settle_after_end(id).await;
        Ok(())
    }

    /// After a run's end is stored: its campaign ends if that was its last run. The end is
    /// stored whatever happens here (a caller retrying it would be refused), so a failure is
    /// only logged; the queue's maintenance settles the campaign on its next round.
    async fn settle_after_end(&self, id: RunId) {
        if let Err(e) = self.settle_campaigns().await {
            eprintln!("wiprig: run {id}: its campaign's end is left to the next round: {e}");
        }
    }
}

/// An optional JSON document as column text.
fn json_text(value: &Option<Value>) -> Result<Option<String>, StoreError> {
    Ok(value.as_ref().map(serde_json::to_string).transpose()?)
}
