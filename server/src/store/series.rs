//! The series: chunked, lossless BLOBs; windowed reads touch only the overlapping chunks.

use super::*;

impl Store {
    /// Full-rate samples of `channels` (all of them when empty) with `t` in `[from_s, to_s)`
    /// (open ends when `None`). Only the chunks overlapping the window are read. A run without
    /// a stored series answers empty columns.
    pub async fn read_series(
        &self,
        run_id: RunId,
        channels: &[&str],
        from_s: Option<f64>,
        to_s: Option<f64>,
    ) -> Result<BTreeMap<String, Vec<f64>>, StoreError> {
        let pieces = self
            .read_series_pieces(run_id, channels, from_s, to_s)
            .await?;
        Ok(pieces
            .into_iter()
            .map(|(channel, pieces)| (channel, pieces.concat()))
            .collect())
    }

    /// [`read_series`](Self::read_series) with each column left in its chunks' pieces, in time
    /// order: for a reader that streams over them (decimation) instead of paying for a whole
    /// run's columns to be copied together (~3 MB for the dashboard's 7 channels).
    pub async fn read_series_pieces(
        &self,
        run_id: RunId,
        channels: &[&str],
        from_s: Option<f64>,
        to_s: Option<f64>,
    ) -> Result<BTreeMap<String, Vec<Vec<f64>>>, StoreError> {
        self.require_run(run_id).await?;
        let stored;
        let wanted: Vec<&str> = if channels.is_empty() {
            stored = self.stored_channels(run_id).await?;
            stored.iter().map(String::as_str).collect()
        } else {
            channels.to_vec()
        };
        for (field, v) in [("from", from_s), ("to", to_s)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(invalid(field, "must be a finite number of seconds"));
            }
        }
        let windowed = from_s.is_some() || to_s.is_some();
        let lo = from_s.unwrap_or(f64::NEG_INFINITY);
        let hi = to_s.unwrap_or(f64::INFINITY);
        let mut out: BTreeMap<String, Vec<Vec<f64>>> =
            wanted.iter().map(|c| (c.to_string(), Vec::new())).collect();
        if lo >= hi || wanted.is_empty() {
            return Ok(out);
        }
        // The chunks overlapping [lo, hi), always including `t` to cut them exactly.
        let mut fetch: Vec<&str> = wanted.clone();
        if windowed && !fetch.contains(&TIME_CHANNEL) {
            fetch.push(TIME_CHANNEL);
        }
        let placeholders = (0..fetch.len())
            .map(|i| format!("?{}", i + 4))
            .collect::<Vec<_>>()
            .join(", ");
        let sql = format!(
            "SELECT channel, chunk_index, n_samples, encoding, data FROM series_chunks \
             WHERE run_id = ?1 AND t_last >= ?2 AND t_first < ?3 AND channel IN ({placeholders}) \
             ORDER BY channel, chunk_index"
        );
        let rows = on_pool!(self, reader, |pool| {
            let mut q = sqlx::query_as::<_, ChunkRow>(sqlf!(self, "{sql}"))
                .bind(run_id)
                .bind(lo)
                .bind(hi);
            for c in &fetch {
                q = q.bind(*c);
            }
            q.fetch_all(pool).await?
        });
        // Decoding is CPU work (tens of ms for a whole run): off the async workers, on every
        // core.
        let mut decoded_rows = Vec::with_capacity(rows.len());
        for part in parallel::on_every_core(rows, decode_rows).await? {
            decoded_rows.extend(part?);
        }
        let rows = decoded_rows;
        let mut decoded: BTreeMap<String, Vec<(i64, Vec<f64>)>> = BTreeMap::new();
        for (channel, index, values) in rows {
            decoded.entry(channel).or_default().push((index, values));
        }
        // Per chunk, the sample range inside the window (from `t`).
        // A channel with no chunk here, in a run that has chunks, but none of that name, is no
        // channel of the run (a typo). Asked only on a miss: a hit costs no extra query.
        if let Some(c) = wanted.iter().find(|c| !decoded.contains_key(**c)) {
            let stored = self.stored_channels(run_id).await?;
            if !stored.is_empty() && !stored.iter().any(|s| s == c) {
                return Err(invalid(
                    "channels",
                    format!("unknown channel {c:?} (known: {})", stored.join(", ")),
                ));
            }
        }
        let ranges: BTreeMap<i64, (usize, usize)> = match decoded.get(TIME_CHANNEL) {
            Some(t_chunks) if windowed => t_chunks
                .iter()
                .map(|(i, t)| {
                    let a = t.partition_point(|&x| x < lo);
                    let b = t.partition_point(|&x| x < hi);
                    (*i, (a, b.max(a)))
                })
                .collect(),
            _ => BTreeMap::new(),
        };
        for c in &wanted {
            let Some(chunks) = decoded.remove(*c) else {
                continue;
            };
            let col = out.get_mut(*c).expect("every wanted channel has a column");
            for (index, mut values) in chunks {
                if windowed {
                    let Some(&(a, b)) = ranges.get(&index) else {
                        return Err(StoreError::Corrupt(format!(
                            "run {run_id}: chunk {index} of {c} has no t chunk"
                        )));
                    };
                    values.truncate(b);
                    values.drain(..a);
                }
                if !values.is_empty() {
                    col.push(values);
                }
            }
        }
        Ok(out)
    }

    /// Stores a chunk of a run that is running, so a crash or a shutdown keeps the data so far.
    /// Ignored (Ok) once the run has ended. Shared, not taken: the caller recycles the chunk's
    /// buffers once this returns. A chunk stored already is not written again, so a retry
    /// after a failure that did commit is harmless.
    pub async fn append_chunk(
        &self,
        run_id: RunId,
        chunk: std::sync::Arc<ChunkRecord>,
    ) -> Result<(), StoreError> {
        self.append_chunks(run_id, vec![chunk]).await
    }

    /// [`append_chunk`](Self::append_chunk) for several chunks, in one transaction (a writer
    /// that fell behind catches up with one commit, not one per chunk).
    pub async fn append_chunks(
        &self,
        run_id: RunId,
        chunks: Vec<std::sync::Arc<ChunkRecord>>,
    ) -> Result<(), StoreError> {
        for chunk in &chunks {
            check_chunk(chunk)?;
        }
        // Encoding is CPU work: off the async workers, on every core.
        let mut encoded = Vec::new();
        for part in parallel::on_every_core(chunks, |part| {
            part.iter()
                .flat_map(|c| encode_chunk(c))
                .collect::<Vec<_>>()
        })
        .await?
        {
            encoded.extend(part);
        }
        in_write_tx!(self, |tx| {
            let running: Option<i64> = sqlx::query_scalar(sqlf!(
                self,
                "SELECT id FROM runs WHERE id = ?1 AND status = 'running'"
            ))
            .bind(run_id)
            .fetch_optional(&mut *tx)
            .await?;
            // Many rows per statement: sqlx runs each statement on the connection's worker
            // thread, and one round trip per chunk (96 for a 60 s run) cost 2-10 ms of thread
            // wake-ups on a 2-vCPU VM, as much as the encoding.
            for batch in encoded
                .chunks(ROWS_PER_INSERT)
                .filter(|_| running.is_some())
            {
                let mut insert = sqlx::QueryBuilder::<DB>::new(
                    "INSERT INTO series_chunks (run_id, channel, chunk_index, first_sample, \
                       n_samples, t_first, t_last, encoding, data) ",
                );
                insert.push_values(batch, |mut row, c| {
                    row.push_bind(run_id)
                        .push_bind(c.channel)
                        .push_bind(c.index as i64)
                        .push_bind(c.first_sample as i64)
                        .push_bind(c.n_samples as i64)
                        .push_bind(c.t_first)
                        .push_bind(c.t_last)
                        .push_bind(c.encoding)
                        .push_bind(c.data.as_slice());
                });
                insert.push(" ON CONFLICT DO NOTHING");
                insert.build().execute(&mut *tx).await?;
            }
            tx.commit().await?;
            Ok(())
        })
    }

    /// The channels stored for a run, by name.
    async fn stored_channels(&self, run_id: RunId) -> Result<Vec<String>, StoreError> {
        Ok(on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT DISTINCT channel FROM series_chunks WHERE run_id = ?1"
            ))
            .bind(run_id)
            .fetch_all(pool)
            .await?
        }))
    }

    /// Total bytes of stored series BLOBs of a run (what the chunks cost on disk, before page
    /// overhead).
    pub async fn series_bytes(&self, run_id: RunId) -> Result<u64, StoreError> {
        let n: Option<i64> = on_pool!(self, reader, |pool| {
            sqlx::query_scalar(sqlf!(
                self,
                "SELECT sum(length(data)) FROM series_chunks WHERE run_id = ?1"
            ))
            .bind(run_id)
            .fetch_one(pool)
            .await?
        });
        Ok(n.unwrap_or(0) as u64)
    }
}

/// A stored chunk row: channel, chunk index, samples, encoding, data.
type ChunkRow = (String, i64, i64, String, Vec<u8>);

/// Decodes chunk rows, keeping their order.
fn decode_rows(rows: Vec<ChunkRow>) -> Result<Vec<(String, i64, Vec<f64>)>, StoreError> {
    rows.into_iter()
        .map(|(channel, index, n, encoding, data)| {
            let values = codec::decode(&encoding, &data, n as usize)?;
            Ok((channel, index, values))
        })
        .collect()
}

/// Refuses a chunk the store could not read back: columns of unequal length, a name missing
/// or twice, no time channel, or times that are not finite and non-decreasing (windowed reads
/// bisect them).
fn check_chunk(chunk: &ChunkRecord) -> Result<(), StoreError> {
    let n = chunk.len();
    let shape_ok = n > 0
        && chunk.columns.len() == chunk.channels.len()
        && chunk.columns.iter().all(|c| c.len() == n)
        && chunk
            .channels
            .iter()
            .enumerate()
            .all(|(i, c)| !c.is_empty() && !chunk.channels[..i].contains(c));
    if !shape_ok {
        return Err(invalid(
            "chunk",
            "a chunk holds named, distinct, non-empty columns of one length",
        ));
    }
    let Some(t) = chunk.time() else {
        return Err(invalid(
            "chunk",
            format!("a chunk needs the time channel `{TIME_CHANNEL}`"),
        ));
    };
    let bad_t = t
        .iter()
        .position(|x| !x.is_finite())
        .or_else(|| t.windows(2).position(|w| w[1] < w[0]).map(|k| k + 1));
    if let Some(k) = bad_t {
        return Err(invalid(
            "series.t",
            format!(
                "t must be finite and non-decreasing (sample {})",
                chunk.first_sample + k
            ),
        ));
    }
    Ok(())
}

/// Every channel of one chunk.
pub(super) fn encode_chunk(chunk: &ChunkRecord) -> Vec<EncodedChunk> {
    let t = chunk.time().unwrap_or(&[]);
    chunk
        .channels
        .iter()
        .zip(&chunk.columns)
        .map(|(channel, values)| encode_one(channel, chunk.index, chunk.first_sample, values, t))
        .collect()
}

/// `values` (non-empty) starting at sample `first`; `t` holds the times from that sample on.
fn encode_one(
    channel: &'static str,
    index: usize,
    first: usize,
    values: &[f64],
    t: &[f64],
) -> EncodedChunk {
    let ts = &t[..values.len()];
    let (encoding, data) = codec::encode(values);
    EncodedChunk {
        channel,
        index,
        first_sample: first,
        n_samples: values.len(),
        t_first: ts[0],
        t_last: ts[ts.len() - 1],
        encoding,
        data,
    }
}

/// Rows per multi-row INSERT: 9 parameters each, far below SQLite's 32766 and PostgreSQL's
/// 65535; a whole 60 s run (12 channels x 8 chunks) goes in one statement.
pub(super) const ROWS_PER_INSERT: usize = 128;
