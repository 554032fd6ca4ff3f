//! Rust firmware of the controller (filled by issue 4).
