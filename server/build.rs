//! Builds the fixed-point C firmware (`firmware/c`, with its own Makefile) into this build's
//! output directory, and the binary embeds it (`src/cli/carried_firmware.rs`), so that the
//! `firmware-compare` preset and `"firmware": "c"` work after a plain `cargo build`, `cargo run`
//! or `cargo install` of the server, with no separate step. The path is passed to the compiler
//! as `WIPRIG_BUILT_FW_C`, with the cfg `wiprig_fw_c_built`. Without make or a C compiler the
//! build goes on with a warning: the rig then says which command builds the C firmware when a
//! run needs it.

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
    println!("cargo::rustc-check-cfg=cfg(wiprig_fw_c_built)");
    match built {
        Ok(o) if o.status.success() => {
            println!("cargo::rustc-cfg=wiprig_fw_c_built");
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
