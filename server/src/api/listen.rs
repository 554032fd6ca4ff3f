//! The HTTP/1.1 listener behind [`super::serve`]: a hand-written accept loop, because
//! `axum::serve` has no read timeouts and no connection cap, so a few thousand clients that
//! connect and send nothing used to take every descriptor until they left.
//!
//! - A request head must arrive within `limits.header_read_timeout_s` (hyper's timer; it also
//!   bounds how long a kept-alive connection idles between requests).
//! - A response the client stops reading is dropped after `limits.send_timeout_s`.
//! - At most `limits.max_connections` connections are served, lowered to fit the descriptor
//!   limit (raised to its hard maximum first) minus a reserve for the database, PTYs and serial
//!   links. At the cap the connection idle the longest (no request in progress, so a client
//!   that connected and sent nothing or half a head first) is closed to admit the new one:
//!   a flood of idle connections cannot keep `/api/health` or a CI job out. Only when every
//!   connection has a request in progress do new ones wait in the kernel's backlog.
//! - After many connections closed, freed heap pages go back to the system (`malloc_trim`):
//!   glibc otherwise keeps a flood's peak resident.
//!
//! The body deadline and the declared-length check are the [`super::body`] middleware's.

use super::AppState;
use super::send_deadline::SendDeadline;
use axum::Router;
use axum::body::{Body, Bytes};
use hyper::body::{Body as HttpBody, Frame, Incoming, SizeHint};
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::{BTreeMap, HashMap};
use std::convert::Infallible;
use std::io;
use std::pin::{Pin, pin};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio_util::sync::CancellationToken;
use tower_service::Service;

/// Descriptors never given to connections: the listener, stdio, the runtime's own, the SQLite
/// pools (a database, WAL and shared-memory file per connection)...
const RESERVE_BASE: u64 = 256;
/// ...and per rig worker, a run's PTY pair, the firmware process's pipes or a serial device.
const RESERVE_PER_WORKER: u64 = 8;
/// A connection's read buffer, which a request's head must fit: hyper's default (~400 KB) times
/// thousands of connections sending long heads slowly would be gigabytes. Twice the longest
/// query any endpoint could want (every channel named is ~100 bytes; 64 KB of repeated names
/// must still reach the handler to be refused by name).
const MAX_BUFFER_BYTES: usize = 128 << 10;
/// Closed connections after which a trim is worth its few milliseconds.
const TRIM_AFTER_CLOSED: usize = 256;
/// How often the trimmer looks.
const TRIM_EVERY: Duration = Duration::from_secs(2);

/// Serves `state`'s router on `listener` until `shutdown` completes; then accepts nothing more,
/// closes idle connections at once, lets requests in progress finish and returns when every
/// connection is closed.
pub async fn serve(
    listener: TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let limits = state.config.limits.clone();
    let descriptors = raise_descriptor_limit();
    let cap = connection_cap(limits.max_connections, descriptors, state.config.workers);
    if cap < limits.max_connections {
        eprintln!(
            "wiprig: serving at most {cap} connections (limits.max_connections is {}, but the descriptor limit is {descriptors} and {} are kept for the database and the rig)",
            limits.max_connections,
            descriptors.saturating_sub(cap as u64),
        );
    }
    let app = super::router(state);
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(Duration::from_secs_f64(limits.header_read_timeout_s))
        .max_buf_size(MAX_BUFFER_BYTES);
    let send_timeout = Duration::from_secs_f64(limits.send_timeout_s);
    deepen_backlog(&listener);
    let table = Arc::new(Table::new(cap));
    tokio::spawn(trimmer(table.clone()));
    // As a task on the runtime's workers, like the connections it spawns (the caller may be
    // `block_on`'s thread, which is no worker).
    let accepting = tokio::spawn(accept_loop(
        listener,
        app,
        http,
        send_timeout,
        table,
        shutdown,
    ));
    accepting.await.map_err(io::Error::other)
}

async fn accept_loop(
    listener: TcpListener,
    app: Router,
    http: hyper::server::conn::http1::Builder,
    send_timeout: Duration,
    table: Arc<Table>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) {
    let cap = table.cap;
    let mut shutdown = pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = &mut shutdown => break,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            // The peer gave up before we accepted: nothing to serve, nothing wrong here.
            Err(e) if is_connection_error(&e) => continue,
            Err(e) => {
                // Out of descriptors despite the reserve, say: retrying at once would spin.
                eprintln!("wiprig: cannot accept a connection: {e}");
                tokio::select! {
                    () = tokio::time::sleep(Duration::from_secs(1)) => continue,
                    () = &mut shutdown => break,
                }
            }
        };
        let permit = tokio::select! {
            p = table.admit() => p,
            () = &mut shutdown => break,
        };
        let (id, evict) = table.register();
        tokio::spawn(connection(
            stream,
            app.clone(),
            http.clone(),
            Registered {
                table: table.clone(),
                id,
                _permit: permit,
            },
            evict,
            send_timeout,
        ));
    }
    drop(listener);
    table.shutdown.cancel();
    table.evict_all_idle();
    // Every connection holds a permit until its task ends: all of them back means all closed.
    let _all = table.slots.acquire_many(cap as u32).await;
}

/// Errors of one connection attempt, not of the listener (as `axum::serve` treats them).
fn is_connection_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    )
}

/// The kernel's queue of connections not yet accepted: a burst larger than it is dropped (each
/// client then waits a second for its SYN to be sent again). tokio listens with 128, which a
/// flood fills whenever the process is not scheduled for a few milliseconds (measured: one
/// client in ~130 waited a second while 5,000 connected; none with 4096). `listen(2)` again
/// on a listening socket only resizes the queue (the kernel caps it at `somaxconn`).
fn deepen_backlog(listener: &TcpListener) {
    use std::os::fd::AsRawFd;
    // SAFETY: the descriptor is the listener's own and stays open for the call.
    if unsafe { libc::listen(listener.as_raw_fd(), BACKLOG) } != 0 {
        eprintln!(
            "wiprig: cannot enlarge the listen backlog: {}",
            io::Error::last_os_error()
        );
    }
}

/// Connections the kernel may queue before they are accepted.
const BACKLOG: libc::c_int = 4096;

/// Raises the soft `RLIMIT_NOFILE` to the hard one (the default soft limit of 1024 is a
/// compatibility value for `select(2)`, which nothing here uses) and answers the soft limit now
/// in force.
fn raise_descriptor_limit() -> u64 {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit/setrlimit only read and write the struct passed.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
        return 1024;
    }
    if limit.rlim_cur < limit.rlim_max {
        // An unlimited hard limit (some BSDs) is not a number of descriptors: ask for a large one.
        let want = limit.rlim_max.min(1 << 20);
        let raised = libc::rlimit {
            rlim_cur: want,
            rlim_max: limit.rlim_max,
        };
        // SAFETY: as above.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            limit.rlim_cur = want;
        }
    }
    // `rlim_t` is `u64` on Linux but not on every target.
    #[allow(clippy::unnecessary_cast)]
    let soft = limit.rlim_cur as u64;
    soft
}

/// Connections served at once: the configured cap, lowered to leave the reserve free.
fn connection_cap(configured: usize, descriptors: u64, workers: usize) -> usize {
    let reserve = RESERVE_BASE + RESERVE_PER_WORKER * workers as u64;
    // With a tiny limit, still serve a few connections (the reserve is a guess, not a need).
    let fits = descriptors.saturating_sub(reserve).max(8);
    configured.min(usize::try_from(fits).unwrap_or(usize::MAX))
}

/// One connection: HTTP/1.1 until the client leaves, a timeout fires, it is evicted, or the
/// server shuts down.
async fn connection(
    stream: TcpStream,
    app: Router,
    http: hyper::server::conn::http1::Builder,
    me: Registered,
    evict: CancellationToken,
    send_timeout: Duration,
) {
    let io = TokioIo::new(SendDeadline::new(stream, send_timeout));
    let (table, id) = (me.table.clone(), me.id);
    let service = hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
        let busy = table.busy(id);
        let mut app = app.clone();
        // Boxed so the connection is `Unpin` and gives its socket back when it ends.
        Box::pin(async move {
            let response = app.call(request).await.unwrap_or_else(|e| match e {});
            // The connection stays busy until the body is sent (an SSE stream is busy while it
            // lasts), not just until the handler returns.
            Ok::<_, Infallible>(response.map(|body| Tracked { body, _busy: busy }))
        })
    });
    let mut conn = http.serve_connection(io, service);
    let shutdown = me.table.shutdown.clone();
    let mut shutting_down = false;
    let ended = loop {
        tokio::select! {
            r = std::future::poll_fn(|cx| conn.poll_without_shutdown(cx)) => break r,
            // Evicted (idle at the cap, or at shutdown): closed at once.
            () = evict.cancelled() => return,
            () = shutdown.cancelled(), if !shutting_down => shutting_down = true,
        }
        // Shutting down: the request in progress finishes (SSE streams end with the runner),
        // then the connection closes.
        Pin::new(&mut conn).graceful_shutdown();
    };
    // Ended without an error (the client closed, or we did after a response): the client may
    // still be sending what its request had, unread by a refusal (401, 413, 408). Evicted
    // meanwhile, it goes at once.
    if ended.is_ok() && !shutting_down {
        let stream = conn.into_parts().io.into_inner().into_inner();
        tokio::select! {
            () = linger_close(stream) => {}
            () = evict.cancelled() => {}
        }
    }
    drop(me);
}

/// Longest a client is read after its answer when the server closes, and how much at most.
const LINGER_TIME: Duration = Duration::from_secs(2);
const LINGER_BYTES: usize = 8 << 20;

/// Closes a connection whose client may still be sending (a body it was refused, say): first
/// the answer's end (FIN), then what the client still sends is read and dropped for a moment.
/// Closing with unread data would answer with a reset, which can destroy the response in the
/// client's buffers before it reads it (the lingering close of other servers). A client that
/// read its answer closes too, which ends this at once.
async fn linger_close(mut stream: TcpStream) {
    use tokio::io::AsyncWriteExt;
    let _ = stream.shutdown().await;
    let deadline = tokio::time::Instant::now() + LINGER_TIME;
    // Allocated only if something comes: most clients just close.
    let mut buf = Vec::new();
    let mut read = 0;
    while read < LINGER_BYTES {
        match tokio::time::timeout_at(deadline, stream.readable()).await {
            Ok(Ok(())) => {}
            // Out of time, or the socket failed.
            _ => return,
        }
        if buf.is_empty() {
            buf = vec![0u8; 16 << 10];
        }
        match stream.try_read(&mut buf) {
            Ok(0) => return,
            Ok(n) => read += n,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            Err(_) => return,
        }
    }
}

/// A connection's place in the table and its slot, both given back when its task ends.
struct Registered {
    table: Arc<Table>,
    id: u64,
    _permit: OwnedSemaphorePermit,
}

impl Drop for Registered {
    fn drop(&mut self) {
        self.table.unregister(self.id);
    }
}

/// The connections served: which are idle (and since when), and the slots of the cap.
struct Table {
    cap: usize,
    slots: Arc<Semaphore>,
    shutdown: CancellationToken,
    inner: Mutex<Inner>,
    closed_since_trim: AtomicUsize,
}

#[derive(Default)]
struct Inner {
    next_id: u64,
    /// Orders idleness: a connection that became idle earlier has a smaller number.
    next_seq: u64,
    conns: HashMap<u64, Entry>,
    /// Idle connections, oldest first: `idle_seq -> id`.
    idle: BTreeMap<u64, u64>,
}

struct Entry {
    /// Requests in progress (their responses not yet sent).
    busy: u32,
    idle_seq: Option<u64>,
    evict: CancellationToken,
}

impl Inner {
    fn mark_idle(&mut self, id: u64) {
        let seq = self.next_seq;
        if let Some(e) = self.conns.get_mut(&id) {
            self.next_seq += 1;
            e.idle_seq = Some(seq);
            self.idle.insert(seq, id);
        }
    }
}

impl Table {
    fn new(cap: usize) -> Self {
        Self {
            cap,
            slots: Arc::new(Semaphore::new(cap)),
            shutdown: CancellationToken::new(),
            inner: Mutex::default(),
            closed_since_trim: AtomicUsize::new(0),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A slot for a connection just accepted: a free one, or the one of the connection idle
    /// the longest, closed for it; with none idle, waits until a connection closes.
    async fn admit(&self) -> OwnedSemaphorePermit {
        if let Ok(permit) = self.slots.clone().try_acquire_owned() {
            return permit;
        }
        self.evict_oldest_idle();
        self.slots
            .clone()
            .acquire_owned()
            .await
            .expect("the semaphore is never closed")
    }

    fn register(&self) -> (u64, CancellationToken) {
        let evict = CancellationToken::new();
        let mut inner = self.lock();
        let id = inner.next_id;
        inner.next_id += 1;
        inner.conns.insert(
            id,
            Entry {
                busy: 0,
                idle_seq: None,
                evict: evict.clone(),
            },
        );
        inner.mark_idle(id);
        (id, evict)
    }

    fn unregister(&self, id: u64) {
        let mut inner = self.lock();
        if let Some(e) = inner.conns.remove(&id)
            && let Some(seq) = e.idle_seq
        {
            inner.idle.remove(&seq);
        }
        self.closed_since_trim.fetch_add(1, Ordering::Relaxed);
    }

    /// Marks a request in progress on `id` until the guard drops.
    fn busy(self: &Arc<Self>, id: u64) -> Busy {
        let mut inner = self.lock();
        if let Some(e) = inner.conns.get_mut(&id) {
            e.busy += 1;
            if let Some(seq) = e.idle_seq.take() {
                inner.idle.remove(&seq);
            }
        }
        Busy {
            table: self.clone(),
            id,
        }
    }

    fn evict_oldest_idle(&self) -> bool {
        let mut inner = self.lock();
        let Some((_, id)) = inner.idle.pop_first() else {
            return false;
        };
        if let Some(e) = inner.conns.get_mut(&id) {
            e.idle_seq = None;
            e.evict.cancel();
        }
        true
    }

    fn evict_all_idle(&self) {
        while self.evict_oldest_idle() {}
    }

    /// Connections open and idle (for tests).
    #[cfg(test)]
    fn counts(&self) -> (usize, usize) {
        let inner = self.lock();
        (inner.conns.len(), inner.idle.len())
    }
}

/// A request in progress on a connection.
struct Busy {
    table: Arc<Table>,
    id: u64,
}

impl Drop for Busy {
    fn drop(&mut self) {
        let mut inner = self.table.lock();
        let Some(e) = inner.conns.get_mut(&self.id) else {
            return;
        };
        e.busy = e.busy.saturating_sub(1);
        if e.busy == 0 && !e.evict.is_cancelled() {
            inner.mark_idle(self.id);
        }
    }
}

/// A response body that keeps its connection marked busy until it is sent or dropped.
struct Tracked {
    body: Body,
    _busy: Busy,
}

impl HttpBody for Tracked {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        Pin::new(&mut self.get_mut().body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

/// Every [`TRIM_EVERY`], gives the heap's free pages back once enough connections closed.
async fn trimmer(table: Arc<Table>) {
    let mut tick = tokio::time::interval(TRIM_EVERY);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = table.shutdown.cancelled() => return,
        }
        if table.closed_since_trim.load(Ordering::Relaxed) >= TRIM_AFTER_CLOSED {
            table.closed_since_trim.store(0, Ordering::Relaxed);
            // Walks every arena: a few milliseconds, off the async workers.
            let _ = tokio::task::spawn_blocking(trim_heap).await;
        }
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn trim_heap() {
    // SAFETY: malloc_trim only returns free memory of glibc's own arenas to the kernel.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Other allocators return memory on their own terms; nothing to ask of them.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn trim_heap() {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_leaves_the_reserve_free() {
        assert_eq!(connection_cap(4096, 1 << 20, 2), 4096);
        assert_eq!(connection_cap(4096, 1024, 2), 1024 - 256 - 16);
        assert_eq!(connection_cap(4096, 100, 2), 8);
    }

    #[tokio::test]
    async fn at_the_cap_the_oldest_idle_connection_makes_room() {
        let table = Arc::new(Table::new(2));
        let p1 = table.admit().await;
        let (a, evict_a) = table.register();
        let p2 = table.admit().await;
        let (b, evict_b) = table.register();
        // `a` has a request in progress: `b` is the only one idle, so it is the one closed.
        let busy = table.busy(a);
        let t = table.clone();
        let third = tokio::spawn(async move { t.admit().await });
        tokio::task::yield_now().await;
        assert!(evict_b.is_cancelled() && !evict_a.is_cancelled());
        // Its task ends: its slot goes to the newcomer.
        table.unregister(b);
        drop(p2);
        let _p3 = third.await.unwrap();
        assert_eq!(table.counts(), (1, 0));
        drop(busy);
        assert_eq!(table.counts(), (1, 1));
        drop(p1);
    }
}
