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
        let wanted: Vec<&str> = if channels.is_empty() {
            CHANNELS.to_vec()
        } else {
            channels.to_vec()
        };
        for c in &wanted {
            if !CHANNELS.contains(c) {
                return Err(invalid(
                    "channels",
                    format!("unknown channel {c:?} (known: {})", CHANNELS.join(", ")),
                ));
            }
        }
        for (field, v) in [("from", from_s), ("to", to_s)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(invalid(field, "must be a finite number of seconds"));
            }
        }
        self.require_run(run_id).await?;
        let windowed = from_s.is_some() || to_s.is_some();
        let lo = from_s.unwrap_or(f64::NEG_INFINITY);
        let hi = to_s.unwrap_or(f64::INFINITY);
        let mut out: BTreeMap<String, Vec<Vec<f64>>> =
            wanted.iter().map(|c| (c.to_string(), Vec::new())).collect();
        if lo >= hi {
            return Ok(out);
        }
        // The chunks overlapping [lo, hi), always including `t` to cut them exactly.
        let mut fetch: Vec<&str> = wanted.clone();
        if windowed && !fetch.contains(&"t") {
            fetch.push("t");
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
        let mut q = sqlx::query_as::<_, ChunkRow>(sqlx::AssertSqlSafe(sql))
            .bind(run_id)
            .bind(lo)
            .bind(hi);
        for c in &fetch {
            q = q.bind(*c);
        }
        let rows = q.fetch_all(&self.reader).await?;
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
        let ranges: BTreeMap<i64, (usize, usize)> = match decoded.get("t") {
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

    /// Stores a chunk recorded while the run is running, so a crash or a shutdown keeps the
    /// data so far. Ignored (Ok) once the run has ended: its result already holds the chunk.
    /// Shared, not taken: the caller recycles the chunk's buffers once this returns.
    pub async fn append_chunk(
        &self,
        run_id: RunId,
        chunk: std::sync::Arc<SeriesChunk>,
    ) -> Result<(), StoreError> {
        if chunk.columns.len() != CHANNELS.len() || chunk.is_empty() {
            return Err(invalid("chunk", "a chunk holds every channel, non-empty"));
        }
        let chunks = tokio::task::spawn_blocking(move || encode_chunk(&chunk))
            .await
            .map_err(|e| StoreError::Corrupt(format!("series encoder panicked: {e}")))?;
        let mut tx = self.begin_write().await?;
        let running: Option<i64> =
            sqlx::query_scalar("SELECT id FROM runs WHERE id = ?1 AND status = 'running'")
                .bind(run_id)
                .fetch_optional(&mut *tx)
                .await?;
        if running.is_some() {
            insert_chunks(&mut tx, run_id, &chunks).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Chunk indexes of a run already stored (all channels of a chunk go in one transaction).
    pub(super) async fn stored_chunks(&self, run_id: RunId) -> Result<BTreeSet<usize>, StoreError> {
        let rows: Vec<i64> =
            sqlx::query_scalar("SELECT DISTINCT chunk_index FROM series_chunks WHERE run_id = ?1")
                .bind(run_id)
                .fetch_all(&self.reader)
                .await?;
        Ok(rows.into_iter().map(|i| i as usize).collect())
    }

    /// Total bytes of stored series BLOBs of a run (what the chunks cost on disk, before page
    /// overhead).
    pub async fn series_bytes(&self, run_id: RunId) -> Result<u64, StoreError> {
        let n: Option<i64> =
            sqlx::query_scalar("SELECT sum(length(data)) FROM series_chunks WHERE run_id = ?1")
                .bind(run_id)
                .fetch_one(&self.reader)
                .await?;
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

/// Encodes chunks `indices` of `series` where they lie, every channel, without copying them
/// out (a whole run is 5.76 MB: copying it was a fifth of persisting it): half on the calling
/// thread, half on a scoped one.
pub(super) fn encode_in_place(
    series: &crate::rig::series::Series,
    indices: &[usize],
) -> Result<Vec<EncodedChunk>, StoreError> {
    let columns: Vec<&[f64]> = CHANNELS
        .iter()
        .map(|c| series.channel(c).unwrap_or(&[]))
        .collect();
    fn chunk_of(column: &[f64], first: usize) -> &[f64] {
        let end = (first + CHUNK_SAMPLES).min(column.len());
        &column[first.min(end)..end]
    }
    let encode = |part: &[usize]| -> Vec<EncodedChunk> {
        let mut out = Vec::with_capacity(part.len() * CHANNELS.len());
        for &index in part {
            let first = index * CHUNK_SAMPLES;
            let t = chunk_of(columns[0], first);
            for (channel, column) in CHANNELS.iter().zip(&columns) {
                // Every column of a Series has t's length; `min` only keeps this panic-free.
                let values = chunk_of(column, first);
                let values = &values[..values.len().min(t.len())];
                if !values.is_empty() {
                    out.push(encode_one(channel, index, first, values, t));
                }
            }
        }
        out
    };
    let (theirs, mine) = indices.split_at(indices.len() / 2);
    if theirs.is_empty() {
        return Ok(encode(mine));
    }
    std::thread::scope(|scope| {
        let other = scope.spawn(|| encode(theirs));
        let mine = encode(mine);
        let mut out = other
            .join()
            .map_err(|_| StoreError::Corrupt("a series encoder thread panicked".into()))?;
        out.extend(mine);
        Ok(out)
    })
}

/// Every channel of one chunk recorded during a run.
pub(super) fn encode_chunk(chunk: &SeriesChunk) -> Vec<EncodedChunk> {
    let t = &chunk.columns[0];
    CHANNELS
        .iter()
        .zip(&chunk.columns)
        .filter(|(_, values)| !values.is_empty())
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

/// Rows per multi-row INSERT: 9 parameters each, far below SQLite's 32766; a whole 60 s run
/// (12 channels x 8 chunks) goes in one statement.
pub(super) const ROWS_PER_INSERT: usize = 128;

/// Inserts encoded chunks inside the caller's transaction, many rows per statement: sqlx runs
/// each statement on the connection's worker thread, and one round trip per chunk (96 for a
/// 60 s run) cost 2-10 ms of thread wake-ups on a 2-vCPU VM, as much as the encoding.
pub(super) async fn insert_chunks(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run_id: RunId,
    chunks: &[EncodedChunk],
) -> Result<(), StoreError> {
    for batch in chunks.chunks(ROWS_PER_INSERT) {
        let mut insert = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
            "INSERT INTO series_chunks (run_id, channel, chunk_index, first_sample, n_samples, \
               t_first, t_last, encoding, data) ",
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
        insert.build().execute(&mut **tx).await?;
    }
    Ok(())
}
