//! The firmware over a real pseudo-terminal through tokio-serial: the same code path as a
//! UART. In-process (the serial loop on one end of `SerialStream::pair()`) and as the
//! `wiprig-firmware` binary opening the PTY's device path.

use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialStream};
use wiprig_firmware::reference::{self, BuildOptions};
use wiprig_firmware::serial::{self, EndReason};
use wiprig_plant_emulator::Params;
use wiprig_protocol::{
    Command, Decoder, Frame, Hello, HelloStatus, MAX_FRAME_LEN, Message, PROTOCOL_VERSION,
    SensorFrame, StatusFlags, encode,
};

fn hello() -> Message {
    Message::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        sample_rate_hz: 1000,
        encoder_counts_per_rev: 57_344,
        gyro_nrad_s_per_lsb: 133_231,
        accel_nm_s2_per_lsb: 10_000_000,
    })
}

fn close_on_exec(port: &SerialStream) {
    use std::os::fd::AsRawFd;
    // SAFETY: fcntl on a file descriptor this process owns; no memory is touched.
    let ok = unsafe { libc::fcntl(port.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC) };
    assert_eq!(ok, 0, "fcntl(FD_CLOEXEC)");
}

async fn send(port: &mut SerialStream, seq: u32, msg: Message) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(&msg, seq, &mut buf).unwrap();
    port.write_all(&buf[..n]).await.unwrap();
}

/// Reads until a frame arrives (heartbeats skipped) or the timeout passes.
async fn receive(port: &mut SerialStream, decoder: &mut Decoder) -> Frame {
    let mut buf = [0u8; 256];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        let n = tokio::time::timeout_at(deadline, port.read(&mut buf))
            .await
            .expect("a reply within 5 s")
            .expect("read");
        let mut got = None;
        decoder.push(&buf[..n], |f| {
            if got.is_none() && !matches!(f.message, Message::DutHeartbeat(_)) {
                got = Some(f);
            }
        });
        if let Some(f) = got {
            return f;
        }
    }
}

/// Handshake, start, a few sensor frames; returns the replies' echoed sequence numbers.
async fn exercise(port: &mut SerialStream) -> Vec<u32> {
    let mut decoder: Decoder = Decoder::new();
    send(port, 1, hello()).await;
    let ack = receive(port, &mut decoder).await;
    assert_eq!(ack.seq, 1);
    assert!(
        matches!(ack.message, Message::HelloAck(a) if a.status == HelloStatus::Ok),
        "{ack:?}"
    );
    send(port, 2, Message::Command(Command::start(0))).await;
    let mut echoed = Vec::new();
    for seq in 3..8 {
        let s = SensorFrame {
            accel_z: 981,
            rig_tick_us: seq * 1000,
            ..SensorFrame::default()
        };
        send(port, seq, Message::SensorFrame(s)).await;
        let reply = receive(port, &mut decoder).await;
        let Message::ActuatorFrame(a) = reply.message else {
            panic!("{reply:?}")
        };
        assert!(a.status.contains(StatusFlags::RUNNING));
        echoed.push(reply.seq);
    }
    assert_eq!(decoder.stats().errors(), 0);
    echoed
}

#[tokio::test]
async fn serial_loop_answers_over_a_pty_pair_and_ends_when_the_port_closes() {
    let (mut rig, dut) = SerialStream::pair().expect("pty pair");
    // The DUT side opened as the binary opens its port: blocking reads with a 1 ms timeout.
    let path = dut.name().expect("the PTY's device path");
    let mut port = tokio_serial::new(&path, 460_800)
        .timeout(Duration::from_millis(1))
        .open_native()
        .expect("open the DUT side");
    drop(dut);
    let mut session = reference::session(&Params::reference(), &BuildOptions::default()).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let firmware = std::thread::spawn(move || serial::run(&mut port, &mut session, &stop));
    assert_eq!(exercise(&mut rig).await, vec![3, 4, 5, 6, 7]);
    drop(rig);
    let summary = tokio::time::timeout(
        Duration::from_secs(5),
        tokio::task::spawn_blocking(move || firmware.join()),
    )
    .await
    .expect("the loop ends within 5 s of the port closing")
    .unwrap()
    .unwrap()
    .unwrap();
    assert_eq!(summary.end, EndReason::PortClosed);
    assert_eq!(summary.frames_in, 7);
    assert!(summary.frames_out >= 6);
}

#[tokio::test]
async fn firmware_binary_runs_on_a_pty_device_path_and_exits_cleanly() {
    let (mut rig, dut) = SerialStream::pair().expect("pty pair");
    let path = dut.name().expect("the slave side has a device path");
    // posix_openpt does not set close-on-exec: without this the child inherits the master and
    // never sees the rig hang up.
    close_on_exec(&rig);
    close_on_exec(&dut);
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_wiprig-firmware"))
        .args(["--port", &path, "--baud", "921600"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn wiprig-firmware");
    // Wait until the binary has the port open before our handle on it goes away.
    let mut stderr = child.stderr.take().unwrap();
    let mut banner = Vec::new();
    let mut byte = [0u8; 1];
    while !banner.ends_with(b"\n") {
        assert_eq!(
            stderr.read(&mut byte).await.unwrap(),
            1,
            "firmware exited early"
        );
        banner.push(byte[0]);
    }
    assert!(
        String::from_utf8_lossy(&banner).contains("listening on"),
        "{banner:?}"
    );
    drop(dut);
    assert_eq!(exercise(&mut rig).await, vec![3, 4, 5, 6, 7]);
    drop(rig);
    let status = tokio::time::timeout(Duration::from_secs(10), child.wait())
        .await
        .unwrap()
        .unwrap();
    let mut rest = String::new();
    stderr.read_to_string(&mut rest).await.unwrap();
    assert!(status.success(), "exit {status:?}: {rest}");
    assert!(rest.contains("PortClosed"), "{rest}");
}
