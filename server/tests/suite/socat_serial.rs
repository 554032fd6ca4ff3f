//! The `serial:PATH@BAUD` link (a real UART to the board) end to end, without a board: socat
//! makes a pair of pseudo-terminals joined back to back, the firmware opens one end as if it
//! were the board's UART and `wiprig run` opens the other as `serial:DIR/rig@446429`.
//!
//! Why: the `pty` link creates its PTY itself and starts the firmware on it, so the code that
//! opens a device by path, sets its baud and lives with whatever is on the other side
//! (`SerialLink`) would otherwise only run with a TMS320 on a USB-UART. A socat pair has no line
//! rate (the baud is accepted and ignored, as by a PTY), so it stands in for the USB-UART: it
//! tests the path, not the wire's speed. Both firmware builds (the Rust one, `wiprig firmware`,
//! and the fixed-point C one) run paper-b's HFMC-on push over it, lockstep and in real time.
//!
//! socat comes from Debian (`apt-get install socat`; `.ci/run` installs it). Without it these
//! tests fail, naming it: a skipped test would pass silently.

use crate::common;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use wiprig_server::rig::link::FirmwareCommand;

/// The rig to itself: a real-time run shares the machine's two cores with nothing else of this
/// binary, so every test here holds this while it runs.
static RIG: Mutex<()> = Mutex::new(());

/// The F2808's nearest rate to 460800 (what a board's link uses).
const BAUD: u32 = 446_429;
const DURATION_S: f64 = 3.0;
const RATE_HZ: u32 = 1000;
/// A hung rig or DUT fails the test rather than the CI job's timeout.
const RUN_TIMEOUT: Duration = Duration::from_secs(120);

fn rust_firmware() -> FirmwareCommand {
    FirmwareCommand {
        program: env!("CARGO_BIN_EXE_wiprig").into(),
        args: vec!["firmware".into()],
    }
}

/// This build's make of the C sources under test (server/build.rs), unless $WIPRIG_FIRMWARE_C
/// names another; else the rig's own lookup (the tree's firmware/c/build).
fn c_firmware() -> FirmwareCommand {
    match option_env!("WIPRIG_BUILT_FW_C") {
        Some(p) if Path::new(p).is_file() && std::env::var_os("WIPRIG_FIRMWARE_C").is_none() => {
            FirmwareCommand {
                program: p.into(),
                args: vec![],
            }
        }
        _ => FirmwareCommand::c_firmware(),
    }
}

/// A socat PTY pair in a temp dir with the firmware on its `dut` end; both are killed when it
/// is dropped, so a failing assertion leaks no process.
struct Bench {
    dir: common::TempDir,
    socat: Child,
    firmware: Option<Child>,
}

impl Bench {
    fn start(name: &str, firmware: &FirmwareCommand) -> Bench {
        let dir = common::TempDir::new(name);
        let at = |name: &str| dir.0.join(name);
        let (rig, dut, log) = (at("rig"), at("dut"), at("socat.log"));
        let end = |p: &Path| format!("pty,raw,echo=0,link={}", p.display());
        let socat = Command::new("socat")
            .args(["-d", "-d", &end(&rig), &end(&dut)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap_or_else(|e| {
                panic!(
                    "cannot start socat ({e}): install it (`apt-get install socat`, as .ci/run \
                     does); these tests need it and are not skipped without it"
                )
            });
        let mut bench = Bench {
            dir,
            socat,
            firmware: None,
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        while !(rig.exists() && dut.exists()) {
            let exited = bench.socat.try_wait().unwrap();
            if exited.is_some() || Instant::now() > deadline {
                let log = std::fs::read_to_string(&log).unwrap_or_default();
                panic!("socat made no PTY pair (exit {exited:?}): {log}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        bench.firmware = Some(start_firmware(firmware, &dut));
        bench
    }

    /// `wiprig run` of paper-b's HFMC-on push, shortened, over the rig's end in `mode`: the
    /// exit code and the report's one run.
    fn run(&self, mode: &str) -> (i32, Value) {
        let wiprig = || Command::new(env!("CARGO_BIN_EXE_wiprig"));
        let shown = wiprig()
            .args(["presets", "show", "paper-b"])
            .output()
            .unwrap();
        assert!(shown.status.success(), "wiprig presets show paper-b failed");
        let mut spec: Value = serde_json::from_slice(&shown.stdout).unwrap();
        spec["link"] = format!("serial:{}@{BAUD}", self.dir.0.join("rig").display()).into();
        spec["timing"]["mode"] = mode.into();
        spec["timing"]["rate_hz"] = RATE_HZ.into();
        let scenarios = spec["scenarios"].as_array_mut().unwrap();
        scenarios.retain(|s| s["name"] == "hfmc-on");
        assert_eq!(scenarios.len(), 1, "paper-b has an hfmc-on scenario");
        scenarios[0]["duration_s"] = DURATION_S.into();
        for push in scenarios[0]["disturbance"]["segments"].as_array().unwrap() {
            let end = push["start_s"].as_f64().unwrap() + push["duration_s"].as_f64().unwrap();
            assert!(end < DURATION_S - 0.5, "push ends too late: {push}");
        }
        let path = |name: &str| self.dir.0.join(name);
        std::fs::write(path("spec.json"), spec.to_string()).unwrap();
        let mut child = wiprig()
            .arg("run")
            .arg(path("spec.json"))
            .arg("--json")
            .arg(path("out.json"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(path("run.log")).unwrap())
            .spawn()
            .unwrap();
        let deadline = Instant::now() + RUN_TIMEOUT;
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!("wiprig run took over {RUN_TIMEOUT:?}");
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let report = std::fs::read_to_string(path("out.json")).unwrap_or_else(|e| {
            let log = std::fs::read_to_string(path("run.log")).unwrap_or_default();
            panic!("no report ({e}), exit {status}: {log}")
        });
        let v: Value = serde_json::from_str(&report).unwrap();
        let code = status.code().expect("wiprig run exited, not killed");
        (code, v["runs"][0].clone())
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        for child in self.firmware.iter_mut().chain([&mut self.socat]) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Starts `fw` on `port` (as a board's firmware, with the link's baud) and waits for its
/// "listening" line, as the pty link does; its later stderr lines go to the test's output.
fn start_firmware(fw: &FirmwareCommand, port: &Path) -> Child {
    let mut child = Command::new(&fw.program)
        .args(&fw.args)
        .arg("--port")
        .arg(port)
        .args(["--baud", &BAUD.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!(
                "cannot start firmware {} ({e}): the C one is built by the server's build \
                 (with make and a C compiler) or `make -C firmware/c`",
                fw.program.display()
            )
        });
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stderr).lines();
        let _ = tx.send(lines.next().and_then(Result::ok));
        for line in lines.map_while(Result::ok) {
            eprintln!("firmware: {line}");
        }
    });
    match rx.recv_timeout(Duration::from_secs(20)) {
        Ok(Some(line)) if line.contains("listening") => eprintln!("firmware: {line}"),
        other => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("firmware {} did not start: {other:?}", fw.program.display());
        }
    }
    child
}

/// One run in `mode` over a fresh pair with `firmware` on it, whose Hello says `identity`.
fn case(firmware: FirmwareCommand, identity: &str, mode: &str) {
    let _rig = RIG.lock().unwrap_or_else(|e| e.into_inner());
    let bench = Bench::start(&format!("socat-{identity}-{mode}"), &firmware);
    let (code, run) = bench.run(mode);
    let t = &run["timing"];
    eprintln!(
        "{identity} {mode}: exit {code}, verdict {}, rtt_p50_us {}, rtt_p99_us {}, frames_lost {}",
        run["verdict"], t["rtt_p50_us"], t["rtt_p99_us"], t["frames_lost"]
    );
    assert_eq!(run["end"]["status"], "completed", "{run}");
    assert_eq!(run["firmware"]["name"], identity, "{run}");
    match (mode, code, run["verdict"].as_str()) {
        (_, 0, Some("pass")) => {}
        // The rig broke its own timing budget (this VM's hypervisor stalls it ~10 ms at times):
        // the run names the stall and says nothing of the DUT or the link; a failure would.
        ("realtime", 3, Some("invalid")) => eprintln!("note: the host stalled: {}", run["invalid"]),
        other => panic!("{other:?}: {run}"),
    }
    if mode == "realtime" {
        let frames = (DURATION_S * f64::from(RATE_HZ)) as u64;
        let lost = t["frames_lost"].as_u64().unwrap();
        assert!(lost * 100 <= frames, "{lost} of {frames} lost: {run}");
        let rtt = t["rtt_p50_us"].as_f64();
        assert!(rtt.is_some_and(|v| v > 0.0), "rtt_p50_us {rtt:?}: {run}");
    }
}

#[test]
fn rust_firmware_over_a_socat_pair_lockstep() {
    case(rust_firmware(), "wiprig-rs", "lockstep");
}

#[test]
fn c_firmware_over_a_socat_pair_lockstep() {
    case(c_firmware(), "wiprig-fw-c", "lockstep");
}

#[test]
fn rust_firmware_over_a_socat_pair_in_real_time() {
    case(rust_firmware(), "wiprig-rs", "realtime");
}

#[test]
fn c_firmware_over_a_socat_pair_in_real_time() {
    case(c_firmware(), "wiprig-fw-c", "realtime");
}
