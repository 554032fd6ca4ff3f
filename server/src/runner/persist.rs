//! Getting the queue's writes into the database whatever the database is doing.
//!
//! A run's end is the one write that must not be dropped: a run whose end never reaches the
//! database stays `running` there forever (its live view never ends, cancel does nothing, its
//! campaign says it finished). So the queue's writes are retried while the storage fault is
//! one that passes (another process holds the lock, the disk is full, the file is read-only
//! for a while), with a backoff, keeping what they would store in memory meanwhile, and every
//! failure is logged. Only a shutdown ends the retries, after a grace: the next start then marks
//! the run `interrupted`, as after a crash.

use crate::store::StoreError;
use std::future::Future;
use std::time::Duration;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// How a failing write is retried.
#[derive(Debug, Clone, Copy)]
pub(super) struct Backoff {
    /// The first wait after a failed attempt; it doubles up to `max`.
    pub first: Duration,
    /// The longest wait between attempts.
    pub max: Duration,
    /// How often a write that keeps failing is logged again (the first failure always is).
    pub log_every: Duration,
    /// After a shutdown begins, how long a pending write keeps trying before it gives up.
    pub shutdown_grace: Duration,
}

impl Backoff {
    /// The queue's: a lock released is seen within `max` plus the attempt's own busy timeout
    /// (which waits on SQLite's lock itself), so a run ends within about a second of the
    /// lock's release.
    pub const QUEUE: Backoff = Backoff {
        first: Duration::from_millis(50),
        max: Duration::from_secs(1),
        log_every: Duration::from_secs(30),
        shutdown_grace: Duration::from_secs(5),
    };
}

/// Runs `write` until it succeeds or fails for good: an error that `retry` refuses is returned
/// at once; one it accepts (normally [`StoreError::is_transient`]) is retried (logged as
/// `what`) until `shutdown` has been cancelled for [`Backoff::QUEUE`]'s grace.
pub(super) async fn persistently<T, F, Fut>(
    what: &str,
    shutdown: &CancellationToken,
    retry: impl Fn(&StoreError) -> bool,
    write: F,
) -> Result<T, StoreError>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<T, StoreError>>,
{
    retry_with(Backoff::QUEUE, what, shutdown, retry, write).await
}

/// [`persistently`] with its `backoff` given.
async fn retry_with<T, F, Fut>(
    policy: Backoff,
    what: &str,
    shutdown: &CancellationToken,
    retry: impl Fn(&StoreError) -> bool,
    mut write: F,
) -> Result<T, StoreError>
where
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<T, StoreError>>,
{
    let started = Instant::now();
    let mut backoff = policy.first;
    let mut attempts = 0u32;
    let mut logged: Option<Instant> = None;
    let mut give_up_at: Option<Instant> = None;
    loop {
        attempts += 1;
        let error = match write().await {
            Ok(v) => {
                if attempts > 1 {
                    eprintln!(
                        "wiprig: {what}: stored after {attempts} attempts ({:.1} s)",
                        started.elapsed().as_secs_f64()
                    );
                }
                return Ok(v);
            }
            Err(e) if !retry(&e) => return Err(e),
            Err(e) => e,
        };
        if shutdown.is_cancelled() {
            let at = *give_up_at.get_or_insert_with(|| Instant::now() + policy.shutdown_grace);
            if Instant::now() >= at {
                eprintln!(
                    "wiprig: {what}: not stored ({error}); giving up at shutdown after {attempts} \
                     attempts: the next start marks it interrupted"
                );
                return Err(error);
            }
        }
        if logged.is_none_or(|at| at.elapsed() >= policy.log_every) {
            eprintln!(
                "wiprig: {what}: not stored yet ({error}); retrying (attempt {attempts}, {:.1} s), \
                 kept in memory meanwhile",
                started.elapsed().as_secs_f64()
            );
            logged = Some(Instant::now());
        }
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(policy.max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    const FAST: Backoff = Backoff {
        first: Duration::from_millis(1),
        max: Duration::from_millis(4),
        log_every: Duration::from_secs(30),
        shutdown_grace: Duration::from_millis(40),
    };

    #[tokio::test]
    async fn transient_faults_are_retried_until_the_write_succeeds() {
        let calls = Cell::new(0);
        let token = CancellationToken::new();
        let got = retry_with(FAST, "test", &token, StoreError::is_transient, || {
            calls.set(calls.get() + 1);
            let n = calls.get();
            async move {
                if n < 20 {
                    Err(StoreError::Busy("locked".into()))
                } else {
                    Ok(n)
                }
            }
        })
        .await;
        assert_eq!(got.unwrap(), 20);
    }

    #[tokio::test]
    async fn a_permanent_error_is_returned_at_once() {
        let calls = Cell::new(0);
        let token = CancellationToken::new();
        let got: Result<(), _> = retry_with(FAST, "test", &token, StoreError::is_transient, || {
            calls.set(calls.get() + 1);
            async { Err(StoreError::Corrupt("bad".into())) }
        })
        .await;
        assert!(matches!(got, Err(StoreError::Corrupt(_))));
        assert_eq!(calls.get(), 1);
    }

    #[tokio::test]
    async fn a_shutdown_ends_the_retries_after_its_grace() {
        let token = CancellationToken::new();
        token.cancel();
        let started = tokio::time::Instant::now();
        let got: Result<(), _> =
            retry_with(FAST, "test", &token, StoreError::is_transient, || async {
                Err(StoreError::Full("no space".into()))
            })
            .await;
        assert!(matches!(got, Err(StoreError::Full(_))));
        let waited = started.elapsed();
        assert!(waited >= FAST.shutdown_grace, "{waited:?}");
    }
}
