//! The pacer against the closed form, over a real PTY pair with an instant firmware.

use super::*;
use std::io::{Read, Write};
use tokio_serial::SerialStream;

/// The timing tests share two cores: one at a time.
pub(crate) static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The frame that makes the instant firmware quit, closing the slave side.
const QUIT: [u8; 2] = [0xff, 0];

/// A PTY pair: the master as a link has it, the slave run by an instant firmware that
/// echoes each frame back as soon as its delimiter is in.
pub(crate) struct Bench {
    pub(crate) master: Option<SerialStream>,
    pub(crate) runtime: Option<tokio::runtime::Runtime>,
    echo: Option<JoinHandle<()>>,
}

impl Bench {
    pub(crate) fn new() -> Self {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        let (master, slave) = {
            let _guard = runtime.enter();
            SerialStream::pair().expect("a PTY pair")
        };
        let mut slave = std::fs::File::from(dup(slave.as_raw_fd()).expect("dup"));
        // SAFETY: fcntl on a descriptor we own; blocking reads keep the echo simple.
        assert_eq!(
            unsafe { libc::fcntl(slave.as_raw_fd(), libc::F_SETFL, 0) },
            0
        );
        let echo = std::thread::spawn(move || {
            let (mut frame, mut buf) = (Vec::new(), [0u8; 512]);
            // The master closing ends the reads (EOF or EIO).
            while let Ok(n @ 1..) = slave.read(&mut buf) {
                for &b in &buf[..n] {
                    frame.push(b);
                    if b == 0 {
                        if frame == QUIT || slave.write_all(&frame).is_err() {
                            return;
                        }
                        frame.clear();
                    }
                }
            }
        });
        Self {
            master: Some(master),
            runtime: Some(runtime),
            echo: Some(echo),
        }
    }

    fn master_fd(&self) -> RawFd {
        self.master.as_ref().map_or(-1, |m| m.as_raw_fd())
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        self.master = None;
        if let Some(echo) = self.echo.take() {
            let _ = echo.join();
        }
    }
}

const FRAME: usize = 28;

fn frame(tag: u8) -> [u8; FRAME] {
    let mut f = [tag; FRAME];
    f[FRAME - 1] = 0;
    f
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Sends a frame every `period` and times each echo, send to last octet taken (s).
fn round_trips(line: LineSpec, period: Duration, frames: usize) -> Vec<f64> {
    // As the real-time loop has it: no timer slack, so the receipt time is the pacer's,
    // not up to 50 us of this thread's oversleep.
    // SAFETY: prctl on the calling thread with a plain integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    let bench = Bench::new();
    let pacer = Pacer::start(bench.master_fd(), &line).expect("pacer");
    let (mut sent, mut reply, mut rtts) = (VecDeque::new(), Vec::new(), Vec::new());
    let mut buf = [0u8; 256];
    let epoch = Instant::now() + Duration::from_millis(5);
    let end = epoch + period * frames as u32 + Duration::from_millis(50);
    let mut k = 0;
    while Instant::now() < end && (k < frames || !sent.is_empty()) {
        let next = if k < frames {
            epoch + period * k as u32
        } else {
            end
        };
        if Instant::now() >= next {
            let tag = (k % 250 + 1) as u8;
            sent.push_back((tag, Instant::now()));
            pacer.send(&frame(tag)).expect("send");
            k += 1;
            continue;
        }
        let n = pacer.take(&mut buf, Some(next)).expect("take");
        let now = Instant::now();
        for &b in &buf[..n] {
            if b != 0 {
                reply.push(b);
                continue;
            }
            // Matched by tag, so a lost echo cannot shift the others.
            while let Some((tag, at)) = sent.pop_front() {
                if reply.first() == Some(&tag) {
                    rtts.push(now.duration_since(at).as_secs_f64());
                    break;
                }
            }
            reply.clear();
        }
    }
    assert!(
        rtts.len() >= frames * 9 / 10,
        "{} of {frames} echoed",
        rtts.len()
    );
    rtts
}

/// On a VM that stalls for milliseconds at times, only the median and the minimum say
/// anything about the pacing; the maximum is the hypervisor's.
fn check_round_trips(line: LineSpec, period: Duration, frames: usize) {
    let _one = lock(&ONE_AT_A_TIME);
    let mut rtts = round_trips(line, period, frames);
    let expected = 2.0 * line.serialization_s(FRAME) + line.dut_compute_s();
    let min = rtts.iter().copied().fold(f64::INFINITY, f64::min);
    let median = median(&mut rtts);
    let us = |s: f64| s * 1e6;
    eprintln!(
        "{} baud: round trip expected {:.1} us, median {:.1} us, min {:.1} us",
        line.baud,
        us(expected),
        us(median),
        us(min)
    );
    assert!(
        (median - expected).abs() < 0.1 * expected,
        "median {median} vs {expected}"
    );
    assert!(min >= expected - 5e-6, "min {min} below {expected}");
}

#[test]
fn pacing_gives_the_round_trip_of_a_446429_baud_line() {
    let line = LineSpec {
        baud: 446_429,
        dut_compute_us: 150.0,
    };
    check_round_trips(line, Duration::from_millis(1), 300);
}

#[test]
fn pacing_follows_the_baud_rate_it_is_given() {
    let line = LineSpec {
        baud: 230_400,
        dut_compute_us: 300.0,
    };
    check_round_trips(line, Duration::from_millis(4), 100);
}

#[test]
fn pacing_queues_a_frame_behind_the_one_on_the_line() {
    let _one = lock(&ONE_AT_A_TIME);
    let line = LineSpec {
        baud: 446_429,
        dut_compute_us: 0.0,
    };
    let bench = Bench::new();
    let pacer = Pacer::start(bench.master_fd(), &line).expect("pacer");
    let frame_s = line.serialization_s(FRAME);
    let mut gaps = Vec::new();
    for tag in 1..=20 {
        let before = Instant::now();
        pacer.send(&frame(tag)).expect("send");
        pacer.send(&frame(tag + 100)).expect("send");
        // Both delivered: two frame times at the least, longer on a loaded machine (the
        // gap between them is what is measured, from the pacer's own stamps).
        let give_up = before + Duration::from_secs(2);
        let new = loop {
            let new: Vec<Instant> = (pacer.delivered().into_iter())
                .filter(|&d| d > before)
                .collect();
            if new.len() >= 2 {
                break new;
            }
            assert!(
                Instant::now() < give_up,
                "two deliveries expected within 2 s, got {new:?}"
            );
            std::thread::sleep(Duration::from_micros(200));
        };
        gaps.push(new[1].duration_since(new[0]).as_secs_f64());
    }
    let median = median(&mut gaps);
    eprintln!(
        "back to back: frame {:.1} us, median gap {:.1} us",
        frame_s * 1e6,
        median * 1e6
    );
    assert!(
        (median - frame_s).abs() < 0.03 * frame_s,
        "gap {median} vs {frame_s}"
    );
}

#[test]
fn pacing_reports_a_closed_dut_side_as_lost() {
    let _one = lock(&ONE_AT_A_TIME);
    let bench = Bench::new();
    let line = LineSpec {
        baud: 446_429,
        dut_compute_us: 0.0,
    };
    let pacer = Pacer::start(bench.master_fd(), &line).expect("pacer");
    let (mut buf, mut got) = ([0u8; 64], 0);
    let deadline = Instant::now() + Duration::from_secs(1);
    pacer.send(&frame(7)).expect("send");
    while got < FRAME && Instant::now() < deadline {
        got += pacer.take(&mut buf, Some(deadline)).expect("the echo");
    }
    assert_eq!(got, FRAME);
    pacer.send(&QUIT).expect("send");
    let lost = loop {
        match pacer.take(&mut buf, Some(deadline)) {
            Ok(0) if Instant::now() >= deadline => panic!("no error after the close"),
            Ok(_) => {}
            Err(e) => break e,
        }
    };
    let words = "the DUT side of the port is closed";
    assert!(
        matches!(&lost, LinkError::Lost(m) if m == words),
        "{lost:?}"
    );
    assert!(matches!(pacer.send(&frame(8)), Err(LinkError::Lost(_))));
}

/// The CPUs `/proc` says thread `tid` of this process may run on.
fn allowed_cpus(tid: &str) -> String {
    std::fs::read_to_string(format!("/proc/self/task/{tid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or("")
        .trim()
        .to_string()
}

#[test]
fn pacing_threads_leave_the_loop_core_they_were_started_from() {
    let _one = lock(&ONE_AT_A_TIME);
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        eprintln!("one core: there is no other core for the pacer to leave the loop's for");
        return;
    }
    let main = allowed_cpus(&std::process::id().to_string());
    let bench = Bench::new();
    let fd = bench.master_fd();
    // Started from a thread pinned to the last core, as the real-time loop's is.
    let pacer = std::thread::spawn(move || {
        // SAFETY: cpu_set_t is plain data; sched_setaffinity on the calling thread.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpus - 1, &mut set);
            assert_eq!(
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set),
                0
            );
        }
        let line = LineSpec {
            baud: 446_429,
            dut_compute_us: 0.0,
        };
        Pacer::start(fd, &line).expect("pacer")
    })
    .join()
    .expect("the starting thread");
    let pacers: Vec<String> = std::fs::read_dir("/proc/self/task")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|tid| {
            std::fs::read_to_string(format!("/proc/self/task/{tid}/comm"))
                .is_ok_and(|c| c.starts_with("wiprig-pace"))
        })
        .collect();
    assert_eq!(pacers.len(), 2, "the TX and RX threads");
    for tid in &pacers {
        assert_eq!(
            allowed_cpus(tid),
            main,
            "pacer thread {tid} kept the loop core's pin"
        );
    }
    drop(pacer);
}
