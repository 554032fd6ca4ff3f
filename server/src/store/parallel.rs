//! Codec work split across the cores on tokio's blocking pool.

use super::StoreError;

/// Runs `work` over `items` cut into one contiguous part per core, each part on tokio's
/// blocking pool, and returns the parts' results in order.
///
/// The blocking pool keeps its threads between calls (10 s idle), so the codecs' thread-local
/// contexts (zstd's tables, the deflate state) are made once per thread. Scoped threads were
/// new on every call and paid for a fresh zstd context each time: about half of a whole run's
/// encode time.
pub(super) async fn on_every_core<T, R>(
    mut items: Vec<T>,
    work: fn(Vec<T>) -> R,
) -> Result<Vec<R>, StoreError>
where
    T: Send + 'static,
    R: Send + 'static,
{
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = items.len().div_ceil(cores.min(items.len()).max(1)).max(1);
    let mut parts = Vec::with_capacity(cores);
    while items.len() > per {
        let rest = items.split_off(per);
        parts.push(std::mem::replace(&mut items, rest));
    }
    parts.push(items);
    let handles: Vec<_> = parts
        .into_iter()
        .map(|part| tokio::task::spawn_blocking(move || work(part)))
        .collect();
    let mut out = Vec::with_capacity(handles.len());
    for handle in handles {
        out.push(
            handle
                .await
                .map_err(|e| StoreError::Corrupt(format!("a series codec thread failed: {e}")))?,
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn parts_come_back_in_order_and_cover_everything() {
        for n in [0usize, 1, 2, 3, 7, 96] {
            let items: Vec<usize> = (0..n).collect();
            let parts = on_every_core(items, |part| part).await.unwrap();
            let joined: Vec<usize> = parts.into_iter().flatten().collect();
            assert_eq!(joined, (0..n).collect::<Vec<_>>(), "n = {n}");
        }
    }
}
