//! SIGBUS becomes an error message and exit status 2 instead of a death by signal.
//!
//! SQLite memory-maps the write-ahead log's index (`<db>-shm`) and writes to it on every read
//! and write transaction. When that file can no longer be written through the mapping (it was
//! made immutable under the running server, or its disk went away), the kernel answers the
//! write with SIGBUS, which no call can return as an error. The server cannot go on without its
//! database, so the handler says what happened, in words a user can act on, and exits with the
//! documented error status. Committed data is safe: it is in the database file and its
//! write-ahead log, which the next start replays.

/// The message the handler writes: fixed, because a signal handler may not allocate.
const MESSAGE: &[u8] = b"wiprig: error: a memory-mapped file could not be accessed (SIGBUS): \
the database's write-ahead log index (<db>-shm) cannot be written, for example because a \
database file was made immutable or its disk failed; exiting (status 2). Committed data stays \
in the database and its write-ahead log.\n";

extern "C" fn on_sigbus(_signal: libc::c_int) {
    // Only async-signal-safe calls: write(2) and _exit(2).
    // SAFETY: MESSAGE is a valid buffer of its length; _exit never returns.
    unsafe {
        libc::write(2, MESSAGE.as_ptr().cast(), MESSAGE.len());
        libc::_exit(2);
    }
}

/// Installs the handler for the rest of the process.
pub fn exit_on_sigbus() {
    // SAFETY: a zeroed sigaction with an empty mask and a handler that only calls
    // async-signal-safe functions is a valid argument to sigaction(2).
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_sigbus as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGBUS, &action, std::ptr::null_mut());
    }
}
