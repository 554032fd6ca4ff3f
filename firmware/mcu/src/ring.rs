//! A single-producer single-consumer byte ring for one interrupt handler and the main loop
//! (RX: the UART interrupt produces, the loop consumes; TX the other way round). Lock-free:
//! each side writes only its own index, with release/acquire ordering, so neither has to mask
//! interrupts to touch it.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicUsize, Ordering};

/// `N` must be a power of two; the ring holds up to `N - 1` octets.
pub struct Ring<const N: usize> {
    buf: UnsafeCell<[u8; N]>,
    /// Next slot the producer writes.
    head: AtomicUsize,
    /// Next slot the consumer reads.
    tail: AtomicUsize,
}

// SAFETY: one producer and one consumer (the callers' contract, stated on each method); a slot
// is written only while the consumer cannot read it, and published by the release store of
// `head`.
unsafe impl<const N: usize> Sync for Ring<N> {}

impl<const N: usize> Default for Ring<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Ring<N> {
    const MASK: usize = {
        assert!(N.is_power_of_two());
        N - 1
    };

    pub const fn new() -> Self {
        Self {
            buf: UnsafeCell::new([0; N]),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
        }
    }

    pub fn len(&self) -> usize {
        self.head
            .load(Ordering::Acquire)
            .wrapping_sub(self.tail.load(Ordering::Acquire))
            & Self::MASK
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Octets the producer may still push.
    pub fn free(&self) -> usize {
        N - 1 - self.len()
    }

    /// Producer side: appends `b`, or returns false when the ring is full.
    pub fn push(&self, b: u8) -> bool {
        let head = self.head.load(Ordering::Relaxed);
        let next = (head + 1) & Self::MASK;
        if next == self.tail.load(Ordering::Acquire) {
            return false;
        }
        // SAFETY: slot `head` is outside what the consumer may read until `head` moves.
        unsafe { (*self.buf.get())[head] = b };
        self.head.store(next, Ordering::Release);
        true
    }

    /// Consumer side: the oldest octet.
    pub fn pop(&self) -> Option<u8> {
        let tail = self.tail.load(Ordering::Relaxed);
        if tail == self.head.load(Ordering::Acquire) {
            return None;
        }
        // SAFETY: slot `tail` was published by the producer's release store of `head`.
        let b = unsafe { (*self.buf.get())[tail] };
        self.tail.store((tail + 1) & Self::MASK, Ordering::Release);
        Some(b)
    }
}
