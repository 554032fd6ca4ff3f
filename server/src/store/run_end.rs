//! A run's end: its result in one transaction, or the error that says why there is none.

use super::*;

impl Store {
    /// Stores a run's result in one transaction: the run row (status `completed` or
    /// `link_lost` per [`RunEnd`], verdict, firmware, JSON documents), one `run_metrics` row per
    /// measured scalar, the verdict rows and the series chunks. Only a queued or running run
    /// can finish: a stored result is never rewritten (Invalid).
    pub async fn finish_run(&self, id: RunId, result: &RunResult) -> Result<(), StoreError> {
        let status = match result.end {
            RunEnd::Completed => RunStatus::Completed,
            RunEnd::LinkLost { .. } => RunStatus::LinkLost,
            RunEnd::Interrupted { .. } => RunStatus::Interrupted,
        };
        let error = match &result.end {
            RunEnd::Completed => None,
            RunEnd::LinkLost { message, .. } => Some(message.as_str()),
            RunEnd::Interrupted { reason, .. } => Some(reason.as_str()),
        };
        let series = &result.series;
        let t = series.channel("t").unwrap_or(&[]);
        // Windowed reads bisect `t`: it must be finite and never decrease.
        let bad_t = t
            .iter()
            .position(|x| !x.is_finite())
            .or_else(|| t.windows(2).position(|w| w[1] < w[0]).map(|k| k + 1));
        if let Some(k) = bad_t {
            return Err(invalid(
                "series.t",
                format!("t must be finite and non-decreasing (sample {k})"),
            ));
        }
        // Encode before taking the write lock: the transaction holds it for the inserts only.
        // Chunks stored while the run ran are not written again: only the others (normally the
        // last, partial one) are encoded.
        let skip = self.stored_chunks(id).await?;
        let missing: Vec<usize> = (0..series.len().div_ceil(CHUNK_SAMPLES))
            .filter(|i| !skip.contains(i))
            .collect();
        // The chunks are encoded where they lie in `result`, which this borrows, so the work
        // stays on this thread (and one scoped helper) instead of going to the blocking pool;
        // `block_in_place` hands this worker's other tasks to the other workers meanwhile. A
        // current-thread runtime (tests, one-off tools) just waits the few ms.
        let multi_thread = tokio::runtime::Handle::try_current()
            .is_ok_and(|h| h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread);
        let chunks = if multi_thread {
            tokio::task::block_in_place(|| encode_in_place(series, &missing))
        } else {
            encode_in_place(series, &missing)
        }?;

        let mut tx = self.begin_write().await?;
        let done = sqlx::query(sqlf!(
            "UPDATE runs SET status = ?2, verdict = ?3, \"end\" = ?4, link = ?5, \
               firmware_name = ?6, firmware_version = ?7, firmware_capabilities = ?8, \
               protocol_version = ?9, metrics = ?10, timing = ?11, realtime = ?12, faults = ?13, \
               error = ?14, invalid = ?15, budget = ?16, host = ?17, \
               started_at = coalesce(started_at, {NOW}), finished_at = {NOW} \
             WHERE id = ?1 AND status IN ('queued', 'running')"
        ))
        .bind(id)
        .bind(status.as_str())
        .bind(if result.passed { "pass" } else { "fail" })
        .bind(serde_json::to_string(&result.end)?)
        .bind(&result.link)
        .bind(&result.firmware.name)
        .bind(&result.firmware.version)
        .bind(i64::from(result.firmware.capabilities))
        .bind(i64::from(result.firmware.protocol_version))
        .bind(serde_json::to_string(&result.metrics)?)
        .bind(serde_json::to_string(&result.timing)?)
        .bind(
            result
                .realtime
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .bind(serde_json::to_string(&result.faults)?)
        .bind(error)
        .bind(result.invalid.as_deref())
        .bind(
            result
                .budget
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .bind(
            result
                .host
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() != 1 {
            tx.rollback().await?;
            return self.transition_checked(id, 0, status).await;
        }

        // One statement each for the metrics and the verdicts (see `series::insert_chunks` for
        // why round trips count here).
        let metrics = metric_values(&result.metrics, &result.timing);
        if !metrics.is_empty() {
            sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO run_metrics (run_id, name, value) ",
            )
            .push_values(&metrics, |mut row, (name, value)| {
                row.push_bind(id).push_bind(*name).push_bind(*value);
            })
            .build()
            .execute(&mut *tx)
            .await?;
        }
        let windows = result
            .criteria
            .iter()
            .map(|v| v.window.as_ref().map(serde_json::to_string).transpose())
            .collect::<Result<Vec<_>, _>>()?;
        let verdicts: Vec<_> = result.criteria.iter().zip(windows).enumerate().collect();
        // A spec may hold any number of criteria: batches stay far below SQLite's 32766
        // parameters.
        for batch in verdicts.chunks(series::ROWS_PER_INSERT) {
            sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO verdicts (run_id, idx, metric, op, \"limit\", value, passed, \"window\", \
                 message) ",
            )
            .push_values(batch, |mut row, (idx, (v, window))| {
                row.push_bind(id)
                    .push_bind(*idx as i64)
                    .push_bind(v.metric.as_str())
                    .push_bind(v.op.symbol())
                    .push_bind(v.limit)
                    .push_bind(v.value)
                    .push_bind(v.passed)
                    .push_bind(window.as_deref())
                    .push_bind(v.message.as_str());
            })
            .build()
            .execute(&mut *tx)
            .await?;
        }
        series::insert_chunks(&mut tx, id, &chunks).await?;
        tx.commit().await?;
        self.checkpoint_in_background();
        Ok(())
    }

    /// A run that could not be carried out (no DUT, refused handshake, ...): `error`, no data.
    pub async fn fail_run(&self, id: RunId, error: &str) -> Result<(), StoreError> {
        let done = self
            .using_reserve(|| async {
                Ok(sqlx::query(sqlf!(
                    "UPDATE runs SET status = 'error', error = ?2, finished_at = {NOW} \
             WHERE id = ?1 AND status IN ('queued', 'running')"
                ))
                .bind(id)
                .bind(error)
                .execute(&self.writer)
                .await?)
            })
            .await?;
        self.transition_checked(id, done.rows_affected(), RunStatus::Error)
            .await
    }
}
