//! Decimated series of finished runs, cached as the response bytes. A finished run's samples
//! never change, so a window asked for once is never decoded and decimated again; the dashboard
//! and CI ask the same windows over and over. Concurrent first requests for one key wait for a
//! single computation instead of each decoding the run (a burst of viewers opening the same
//! run costs one decode).

use crate::store::RunId;
use axum::body::Bytes;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use tokio::sync::OnceCell;

/// What identifies a response: the run and the normalized query.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SeriesKey {
    pub run: RunId,
    pub channels: Vec<&'static str>,
    /// `f64::to_bits` of the window ends (exact: the same text parses to the same bits).
    pub from: Option<u64>,
    pub to: Option<u64>,
    pub max_points: usize,
}

type Slot = Arc<OnceCell<Bytes>>;

/// A size-bounded cache, oldest entry evicted first.
#[derive(Debug)]
pub struct SeriesCache {
    inner: Mutex<Inner>,
    max_bytes: usize,
}

#[derive(Debug, Default)]
struct Inner {
    slots: HashMap<SeriesKey, Slot>,
    order: VecDeque<(SeriesKey, usize)>,
    bytes: usize,
}

impl SeriesCache {
    pub fn new(max_bytes: usize) -> Self {
        Self {
            inner: Mutex::default(),
            max_bytes,
        }
    }

    /// The cached response for `key`, computing it with `make` once if absent. An error is
    /// returned to every waiter and nothing is cached.
    pub async fn get_or_try_insert<E, F, Fut>(&self, key: SeriesKey, make: F) -> Result<Bytes, E>
    where
        F: FnOnce() -> Fut,
        Fut: std::future::Future<Output = Result<Bytes, E>>,
    {
        let slot = {
            let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
            inner.slots.entry(key.clone()).or_default().clone()
        };
        let mut made = false;
        let result = slot
            .get_or_try_init(|| async {
                made = true;
                make().await
            })
            .await;
        match result {
            Ok(bytes) => {
                let bytes = bytes.clone();
                if made {
                    self.account(key, bytes.len());
                }
                Ok(bytes)
            }
            Err(e) => {
                let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                if inner.slots.get(&key).is_some_and(|s| s.get().is_none()) {
                    inner.slots.remove(&key);
                }
                Err(e)
            }
        }
    }

    /// Books a new entry's size and evicts the oldest until the cache fits.
    fn account(&self, key: SeriesKey, len: usize) {
        let mut inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        inner.order.push_back((key, len));
        inner.bytes += len;
        while inner.bytes > self.max_bytes && inner.order.len() > 1 {
            let Some((old, old_len)) = inner.order.pop_front() else {
                break;
            };
            inner.slots.remove(&old);
            inner.bytes -= old_len;
        }
    }

    /// Entries and bytes held (for tests and diagnostics).
    pub fn usage(&self) -> (usize, usize) {
        let inner = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        (inner.order.len(), inner.bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn key(run: RunId) -> SeriesKey {
        SeriesKey {
            run,
            channels: vec!["theta"],
            from: None,
            to: None,
            max_points: 100,
        }
    }

    #[tokio::test]
    async fn computes_once_for_concurrent_requests_and_evicts_the_oldest() {
        let cache = Arc::new(SeriesCache::new(10));
        let calls = Arc::new(AtomicUsize::new(0));
        let mut tasks = Vec::new();
        for _ in 0..16 {
            let (cache, calls) = (cache.clone(), calls.clone());
            tasks.push(tokio::spawn(async move {
                cache
                    .get_or_try_insert(key(1), || async {
                        calls.fetch_add(1, Ordering::SeqCst);
                        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
                        Ok::<_, ()>(Bytes::from_static(b"abcdef"))
                    })
                    .await
            }));
        }
        for t in tasks {
            assert_eq!(t.await.unwrap().unwrap(), "abcdef");
        }
        assert_eq!(calls.load(Ordering::SeqCst), 1);
        assert_eq!(cache.usage(), (1, 6));
        // A second entry over the budget evicts the first.
        let b = cache
            .get_or_try_insert(key(2), || async {
                Ok::<_, ()>(Bytes::from_static(b"ghijkl"))
            })
            .await
            .unwrap();
        assert_eq!(b, "ghijkl");
        assert_eq!(cache.usage(), (1, 6));
    }

    #[tokio::test]
    async fn an_error_is_not_cached() {
        let cache = SeriesCache::new(100);
        let e = cache
            .get_or_try_insert(key(1), || async { Err::<Bytes, _>("no") })
            .await;
        assert_eq!(e, Err("no"));
        let ok = cache
            .get_or_try_insert(key(1), || async { Ok::<_, &str>(Bytes::from_static(b"x")) })
            .await;
        assert_eq!(ok.unwrap(), "x");
    }
}
