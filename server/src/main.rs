//! `wiprig`: the thin binary over the `wiprig_server` library. Exit codes: 0 success (all
//! criteria passed), 1 a criterion failed, 2 an error (bad input, I/O).

use std::process::ExitCode;

fn main() -> ExitCode {
    wiprig_server::cli::main()
}
