//! Prints the golden-vector files from the cases in `tests/support/mod.rs`.
//!
//! The checked-in files under `vectors/` are normative; `tests/golden.rs`
//! compares them with this output and fails on any difference, so a change of
//! the cases (or of the encoder) is never silently absorbed. To add a vector,
//! add a case, run
//!
//! ```text
//! cargo run -p wiprig-protocol --example gen_vectors -- vectors > protocol/vectors/vectors.txt
//! cargo run -p wiprig-protocol --example gen_vectors -- invalid > protocol/vectors/invalid.txt
//! cargo run -p wiprig-protocol --example gen_vectors -- lenient > protocol/vectors/lenient.txt
//! ```
//!
//! review the diff, and re-run `python3 protocol/vectors/verify_vectors.py`.

#[path = "../tests/support/mod.rs"]
mod support;

fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    match which.as_str() {
        "vectors" => print!("{}", support::vectors_file()),
        "invalid" => print!("{}", support::invalid_file()),
        "lenient" => print!("{}", support::lenient_file()),
        _ => {
            eprintln!("usage: gen_vectors vectors|invalid|lenient");
            std::process::exit(2);
        }
    }
}
