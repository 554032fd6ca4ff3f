//! The MCU firmware (`firmware/mcu/`: the Rust session and controller as a bare-metal
//! Cortex-M3 image) under QEMU's `lm3s6965evb`, as a DUT on the pty link, its UART on the
//! rig's pseudo-terminal.
//!
//! Against the host build of the same Rust code, paper-b gives the same verdicts, and the
//! series agree sample for sample. Why the tolerance is zero: the image runs the host's
//! session and controller source with the host's design constants, printed so they read back
//! to the same bits. Every math function comes from the same `libm` crate, at the same version,
//! on both sides (the core never calls the platform's libm, glibc on the host). Basic `f64`
//! arithmetic is correctly rounded IEEE 754 on both: SSE2 on x86-64, compiler-builtins' soft
//! float on the FPU-less M3. Rust never fuses a multiply and an add unless asked. So the
//! replies are the same octets and the closed loop the same numbers. A difference would mean
//! the builds diverged: another libm version, a changed design, a miscompiled soft-float routine.
//!
//! QEMU must be installed, and the test fails without it: `.ci/run` installs it.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;
use wiprig_server::rig::campaign::{CollectedRun, run_scenario};
use wiprig_server::rig::link::{FirmwareCommand, LinkKind, PtyLink};
use wiprig_server::rig::lockstep::{self, RunEnd};
use wiprig_server::rig::presets;
use wiprig_server::rig::series::CHANNELS;
use wiprig_server::rig::sink::SeriesCollector;
use wiprig_server::rig::spec::CampaignSpec;

const MCU_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../firmware/mcu");

/// Builds the image once per test binary (`scripts/test` builds it before the Rust tests, so
/// this is quick there), after checking that QEMU is there to run it.
fn image() -> &'static Path {
    static IMAGE: OnceLock<PathBuf> = OnceLock::new();
    IMAGE.get_or_init(|| {
        let qemu = Command::new("qemu-system-arm").arg("--version").output();
        assert!(
            qemu.is_ok_and(|o| o.status.success()),
            "qemu-system-arm is missing: install it with `apt-get install qemu-system-arm`"
        );
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let manifest = format!("{MCU_DIR}/Cargo.toml");
        let out = Command::new(cargo)
            .args([
                "build",
                "--release",
                "--locked",
                "--target",
                "thumbv7m-none-eabi",
            ])
            .args(["--manifest-path", &manifest])
            // The image goes where the rig looks for it, whatever this build was told.
            .env_remove("CARGO_TARGET_DIR")
            .env_remove("CARGO_BUILD_TARGET")
            .env_remove("RUSTFLAGS")
            .output()
            .expect("run cargo");
        assert!(
            out.status.success(),
            "cargo build of firmware/mcu failed (is the target installed? `rustup target add \
             thumbv7m-none-eabi`):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let image = Path::new(MCU_DIR).join("target/thumbv7m-none-eabi/release/wiprig-mcu");
        assert!(image.is_file(), "{} was not built", image.display());
        image
    })
}

/// The rig's command for `mcu` runs the image just built.
fn mcu_command() -> FirmwareCommand {
    let built = image().canonicalize().unwrap();
    let command = FirmwareCommand::named("mcu").expect("mcu is a known firmware");
    assert_eq!(command.program, Path::new("qemu-system-arm"));
    let kernel = command
        .args
        .iter()
        .skip_while(|a| *a != "-kernel")
        .nth(1)
        .expect("a -kernel argument");
    assert_eq!(
        Path::new(kernel).canonicalize().ok().as_deref(),
        Some(built.as_path()),
        "the rig would run another image"
    );
    command
}

fn paper_b(firmware: &str) -> CampaignSpec {
    let mut spec = presets::preset("paper-b").unwrap();
    spec.link = LinkKind::Pty;
    spec.firmware = Some(firmware.to_string());
    spec
}

#[test]
fn paper_b_on_the_mcu_gives_the_host_builds_verdicts_sample_for_sample() {
    mcu_command();
    let scenarios = paper_b("rust").scenarios.len();
    // Both scenarios at once: the MCU's are the long ones (a QEMU round trip per sample).
    let runs: Vec<(CollectedRun, CollectedRun)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..scenarios)
            .map(|i| {
                s.spawn(move || {
                    let mcu = run_scenario(&paper_b("mcu"), i).unwrap();
                    let rust = run_scenario(&paper_b("rust"), i).unwrap();
                    (rust, mcu)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (rust, mcu) in &runs {
        let name = &mcu.scenario;
        assert_eq!(rust.firmware.name, "wiprig-rs");
        assert_eq!(mcu.firmware.name, "wiprig-mcu", "{name}");
        assert_eq!(mcu.firmware.version, env!("CARGO_PKG_VERSION"));
        assert!(
            matches!(mcu.end, RunEnd::Completed),
            "{name}: {:?}",
            mcu.end
        );
        assert_eq!(rust.passed, mcu.passed, "{name}");
        let verdicts = |r: &CollectedRun| r.criteria.iter().map(|v| v.passed).collect::<Vec<_>>();
        assert_eq!(verdicts(rust), verdicts(mcu), "{name}");
        assert_eq!(mcu.timing.crc_errors, 0, "{name}");
        assert_eq!(rust.series.len(), mcu.series.len(), "{name}");
        let mut worst = Vec::new();
        for ch in CHANNELS {
            let d = common::max_abs_diff(
                rust.series.channel(ch).unwrap(),
                mcu.series.channel(ch).unwrap(),
            );
            worst.push(format!("{ch} {d:.3e}"));
            assert_eq!(
                d, 0.0,
                "{name}: {ch} differs by up to {d} (see the module comment)"
            );
        }
        println!("{name}: max |mcu - rust| per sample: {}", worst.join(", "));
    }
    assert!(runs.iter().all(|(r, m)| r.passed && m.passed));
}

/// A 3 s stand, 1 % of the octets corrupted in both directions from 1 s to 2 s. A frame the
/// noise hits gets no reply, and the rig waits out its reply timeout for it: 100 ms, not the
/// default second, or the noise would take minutes (a QEMU round trip is ~1-2 ms).
fn noisy_stand() -> CampaignSpec {
    CampaignSpec::from_json(
        r#"{
  "name": "mcu-noise", "link": "pty", "firmware": "mcu", "seed": 7,
  "timing": {"reply_timeout_ms": 100},
  "scenarios": [{"name": "stand", "duration_s": 3.0, "disturbance": [],
    "faults": [{"from_s": 1.0, "to_s": 2.0, "fault": {"type": "link", "corrupt_byte_probability": 0.01}}]}]
}"#,
    )
    .unwrap()
}

#[test]
fn the_mcus_uart_survives_one_percent_byte_corruption() {
    mcu_command();
    let r = run_scenario(&noisy_stand(), 0).unwrap();
    assert!(matches!(r.end, RunEnd::Completed), "{:?}", r.end);
    println!(
        "1 % octet noise for 1 s: {} CRC errors at the rig, {} frames lost",
        r.timing.crc_errors, r.timing.frames_lost
    );
    // Corrupted replies fail the rig's CRC; corrupted sensor frames fail the MCU's and get no
    // reply. Either way the MCU's decoder resynchronises at the next delimiter. About 1000
    // frames each way of ~28 octets are under the noise: a quarter or so are hit.
    assert!(
        r.timing.crc_errors > 20,
        "crc errors {}",
        r.timing.crc_errors
    );
    assert!(r.timing.frames_lost > 20, "lost {}", r.timing.frames_lost);
    assert!(
        !r.metrics.fell,
        "a 1 % octet-error line must not topple the robot"
    );
    // Every sample was taken, to the end.
    let t = r.series.channel("t").unwrap();
    assert!(*t.last().unwrap() > 2.99);
}

#[test]
fn killing_qemu_mid_run_ends_the_run_link_lost_with_its_data() {
    let command = mcu_command();
    let mut spec = paper_b("mcu");
    spec.scenarios.retain(|s| s.name == "hfmc-on");
    let mut link = PtyLink::spawn(&command).expect("start QEMU");
    let pid = link.dut_pid();
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(3));
        // The QEMU this test started, by its pid.
        let status = Command::new("kill")
            .args(["-KILL", &pid.to_string()])
            .status();
        assert!(status.is_ok_and(|s| s.success()), "kill {pid}");
    });
    let mut sink = SeriesCollector::default();
    let result = lockstep::run(&spec, 0, &mut link, &mut sink).unwrap();
    killer.join().unwrap();
    let RunEnd::LinkLost { at_s, message } = &result.end else {
        panic!("expected link_lost, got {:?}", result.end)
    };
    assert!(!result.passed);
    assert!(*at_s > 0.0 && *at_s < 60.0, "lost at {at_s}: {message}");
    // The data so far is kept, up to the period before the loss.
    let series = sink.series();
    let t = series.channel("t").unwrap();
    let last = *t.last().expect("samples before the loss");
    assert!(
        at_s - last <= 3.0e-3 + 1e-9,
        "last sample {last} s, lost at {at_s} s"
    );
}

/// Names of the symbols in an ELF32 little-endian file's `.symtab`.
fn elf32_symbols(elf: &[u8]) -> Vec<String> {
    let u16_at = |o: usize| u16::from_le_bytes([elf[o], elf[o + 1]]) as usize;
    let u32_at = |o: usize| u32::from_le_bytes(elf[o..o + 4].try_into().unwrap()) as usize;
    assert_eq!(&elf[..4], b"\x7fELF");
    assert_eq!((elf[4], elf[5]), (1, 1), "ELF32, little endian");
    assert_eq!(u16_at(18), 40, "e_machine: ARM");
    let (shoff, shentsize, shnum) = (u32_at(0x20), u16_at(0x2E), u16_at(0x30));
    let section = |i: usize| shoff + i * shentsize;
    let mut names = Vec::new();
    for i in 0..shnum {
        let sh = section(i);
        if u32_at(sh + 4) != 2 {
            continue; // not SHT_SYMTAB
        }
        let (off, size, link) = (u32_at(sh + 16), u32_at(sh + 20), u32_at(sh + 24));
        let strtab = u32_at(section(link) + 16);
        for sym in (off..off + size).step_by(16) {
            let start = strtab + u32_at(sym);
            let end = start + elf[start..].iter().position(|&b| b == 0).unwrap();
            names.push(String::from_utf8_lossy(&elf[start..end]).into_owned());
        }
    }
    names
}

#[test]
fn the_image_has_no_heap_allocator_and_no_std() {
    let elf = std::fs::read(image()).unwrap();
    let symbols = elf32_symbols(&elf);
    // Not vacuous: the parse finds the image's own symbols.
    for expected in ["Reset", "__INTERRUPTS", "DefaultHandler"] {
        assert!(
            symbols.iter().any(|s| s == expected),
            "{expected} not among {} symbols",
            symbols.len()
        );
    }
    assert!(
        symbols.iter().any(|s| s.contains("wiprig_firmware")),
        "the session is linked in"
    );
    // A global allocator shows as the allocation shims (`__rdl_*` behind the default one,
    // `__rg_*` behind a `#[global_allocator]`); std or alloc code as their crates' mangled
    // paths (legacy `_ZN3std...`, v0 `...C3std...` or `..._3std...`).
    let heap = [
        "__rust_alloc",
        "__rust_dealloc",
        "__rust_realloc",
        "__rust_alloc_zeroed",
        "__rdl_alloc",
        "__rg_alloc",
        "__rust_alloc_error_handler",
    ];
    let from_crate = |s: &str, krate: &str| {
        let len = format!("{}{krate}", krate.len());
        s.starts_with(&format!("_ZN{len}"))
            || (s.starts_with("_R")
                && (s.contains(&format!("C{len}")) || s.contains(&format!("_{len}"))))
    };
    let found: Vec<&String> = symbols
        .iter()
        .filter(|s| {
            heap.iter().any(|h| s.contains(h)) || from_crate(s, "std") || from_crate(s, "alloc")
        })
        .collect();
    assert!(
        found.is_empty(),
        "heap or std symbols in the image: {found:?}"
    );
    // The full identity is in the image (the wire's name field holds only `wiprig-mcu`).
    let identity = b"wiprig-mcu 0.1.0 (cortex-m3, qemu lm3s6965evb)";
    assert!(
        elf.windows(identity.len()).any(|w| w == identity),
        "identity string missing"
    );
}
