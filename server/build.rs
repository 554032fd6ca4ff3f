//! Builds the fixed-point C firmware (`firmware/c`, with its own Makefile) into this build's
//! output directory, so that the binary's `firmware-compare` preset and `"firmware": "c"` work
//! after a plain `cargo build` or `cargo run` of the server, with no separate step. The path is
//! passed to the binary as `WIPRIG_BUILT_FW_C`. Without make or a C compiler the build goes on
//! with a warning: the rig then says which command builds the C firmware when a run needs it.

use std::path::PathBuf;
use std::process::Command;

fn main() {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let source = manifest.join("../firmware/c");
    let protocol = manifest.join("../protocol/c");
    for dir in ["src", "include", "hal", "generated", "Makefile"] {
        println!("cargo:rerun-if-changed={}", source.join(dir).display());
    }
    for dir in ["src", "include"] {
        println!("cargo:rerun-if-changed={}", protocol.join(dir).display());
    }
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets it")).join("fw-c");
    let built = Command::new("make")
        .arg("-s")
        .arg("-C")
        .arg(&source)
        .arg(format!("BUILD={}", out.display()))
        .arg(out.join("wiprig-fw-c"))
        .output();
    match built {
        Ok(o) if o.status.success() => {
            println!(
                "cargo:rustc-env=WIPRIG_BUILT_FW_C={}",
                out.join("wiprig-fw-c").display()
            );
        }
        Ok(o) => println!(
            "cargo:warning=the C firmware did not build (make -C firmware/c): {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => println!("cargo:warning=the C firmware was not built (no make: {e})"),
    }
}
