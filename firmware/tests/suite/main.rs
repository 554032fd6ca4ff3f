//! The firmware's integration tests, one binary (each module was its own test file; one link
//! instead of six). nextest still runs every test in its own process.

mod c_header;
mod closed_loop;
mod delay_margin;
mod design;
mod serial;
mod session;
