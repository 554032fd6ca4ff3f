//! Compiles the C99 protocol library (`protocol/c/src`) and the test-only ABI
//! table (`csrc/abi.c`) into a static library linked into this crate.
//!
//! The C library is built with the same strict warnings as `make -C protocol/c
//! test`, as errors, with its default options (16-bit octet words as on the
//! C28x, 32-bit counters) and the CRC variant selected by this crate's
//! features (`crc-bitwise`, `crc-nibble`; default: the 256-entry table).

use std::path::PathBuf;

fn main() {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let c_dir = manifest.join("../c");
    let sources = [
        "src/wp_budget.c",
        "src/wp_cobs.c",
        "src/wp_crc.c",
        "src/wp_decoder.c",
        "src/wp_frame.c",
    ];

    let mut build = cc::Build::new();
    build
        .std("c99")
        .include(c_dir.join("include"))
        .warnings(true)
        .extra_warnings(true)
        .warnings_into_errors(true)
        .flag_if_supported("-pedantic")
        .flag_if_supported("-Wconversion")
        .flag_if_supported("-Wsign-conversion")
        .flag_if_supported("-Wshadow");
    // Features are additive, so with both enabled (e.g. --all-features) the
    // bitwise CRC wins; the C code rejects both macros at once.
    if std::env::var_os("CARGO_FEATURE_CRC_BITWISE").is_some() {
        build.define("WP_CRC_BITWISE", None);
    } else if std::env::var_os("CARGO_FEATURE_CRC_NIBBLE").is_some() {
        build.define("WP_CRC_NIBBLE", None);
    }
    for src in sources {
        let path = c_dir.join(src);
        println!("cargo:rerun-if-changed={}", path.display());
        build.file(path);
    }
    build.file(manifest.join("csrc/abi.c"));
    println!("cargo:rerun-if-changed=csrc/abi.c");
    println!(
        "cargo:rerun-if-changed={}",
        c_dir.join("include/wiprig_proto.h").display()
    );
    build.compile("wiprig_proto");
}
