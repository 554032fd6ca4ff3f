//! Wire protocol (filled by issue 3).
