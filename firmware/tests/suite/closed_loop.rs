//! The reference firmware in closed loop with the plant emulator, in-process and without the
//! wire: every sample goes plant -> raw sensors -> SensorFrame -> Session -> ActuatorFrame ->
//! plant, as the rig will do it. The checks are the paper's experiments (docs/model.md).

use std::f64::consts::PI;
use wiprig_firmware::controller::HfmcConfig;
use wiprig_firmware::reference::{self, BuildOptions, DesignedGains};
use wiprig_firmware::session::{DutState, Session};
use wiprig_plant_emulator::disturbance::DisturbanceScript;
use wiprig_plant_emulator::{
    Input, Params, Plant, PlantConfig, PlantState, SensorConfig, SensorContext, Sensors,
};
use wiprig_protocol::{
    Command, Configure, DeadZone, Frame, Hello, HelloStatus, Message, PROTOCOL_VERSION, StatusFlags,
};

const RATE_HZ: u32 = 1000;

struct Outcome {
    max_tilt_rad: f64,
    final_phi: f64,
    min_phi: f64,
    fell: bool,
    /// (true F_d, F_hat) per sample after calibration.
    fd: Vec<(f64, f64)>,
    saturated_samples: usize,
}

fn hello(sensor_config: &SensorConfig, params: &Params) -> Hello {
    let scales = sensor_config.scales(params.n);
    Hello {
        protocol_version: PROTOCOL_VERSION,
        sample_rate_hz: RATE_HZ,
        encoder_counts_per_rev: (2.0 * PI / scales.encoder_rad_per_count).round() as u32,
        gyro_nrad_s_per_lsb: (scales.gyro_rad_s_per_lsb * 1e9).round() as u32,
        accel_nm_s2_per_lsb: (scales.accel_m_s2_per_lsb * 1e9).round() as u32,
    }
}

/// Exchanges one frame with the session and returns its replies.
fn exchange(
    session: &mut Session<DesignedGains>,
    seq: &mut u32,
    msg: Message,
    now_us: u64,
) -> Vec<Message> {
    *seq += 1;
    let mut replies = Vec::new();
    session.on_frame(&Frame::new(*seq, msg), now_us, &mut |f| {
        replies.push(f.message)
    });
    replies
}

fn run(
    script_json: &str,
    configure: Option<Configure>,
    x0: PlantState,
    seconds: f64,
    seed: u64,
) -> Outcome {
    let params = Params::reference();
    let plant = Plant::new(PlantConfig::new(params));
    let sensor_config = SensorConfig::default();
    let mut sensors = Sensors::new(sensor_config, seed).unwrap();
    let ctx = SensorContext {
        n_gear: params.n,
        r_m: params.r,
        g_m_s2: params.g,
        sample_rate_hz: f64::from(RATE_HZ),
    };
    let script =
        DisturbanceScript::from_json(script_json, |p| Err(format!("no file {p}"))).unwrap();
    let mut session = reference::session(&params, &BuildOptions::default()).unwrap();
    let mut seq = 0;
    let mut now = 0u64;

    let acks = exchange(
        &mut session,
        &mut seq,
        Message::Hello(hello(&sensor_config, &params)),
        now,
    );
    assert!(
        matches!(acks.as_slice(), [Message::HelloAck(a)] if a.status == HelloStatus::Ok),
        "{acks:?}"
    );
    if let Some(cfg) = configure {
        let reply = exchange(&mut session, &mut seq, Message::Configure(cfg), now);
        assert!(
            matches!(reply.as_slice(), [Message::ConfigureAck(_)]),
            "{reply:?}"
        );
    }
    exchange(
        &mut session,
        &mut seq,
        Message::Command(Command::start(0)),
        now,
    );
    assert_eq!(session.state(), DutState::Running);

    let dt = 1.0 / f64::from(RATE_HZ);
    let mut state = x0;
    let mut kin = wiprig_plant_emulator::Kinematics {
        phi: state.phi,
        phi_dot: state.phi_dot,
        theta: state.theta,
        theta_dot: state.theta_dot,
        ..Default::default()
    };
    let mut out = Outcome {
        max_tilt_rad: 0.0,
        final_phi: 0.0,
        min_phi: 0.0,
        fell: false,
        fd: vec![],
        saturated_samples: 0,
    };
    let mut t_run = 0.0; // time since calibration ended: the script's clock
    let steps = (seconds * f64::from(RATE_HZ)) as usize;
    let mut k = 0;
    while k < steps {
        let raw = sensors.sample(&kin, &ctx);
        let frame = wiprig_protocol::SensorFrame {
            encoder_left: raw.enc_left,
            encoder_right: raw.enc_right,
            gyro: raw.gyro,
            accel_x: raw.acc_x,
            accel_z: raw.acc_z,
            rig_tick_us: now as u32,
        };
        let replies = exchange(&mut session, &mut seq, Message::SensorFrame(frame), now);
        let [Message::ActuatorFrame(act)] = replies.as_slice() else {
            panic!("{replies:?}")
        };
        now += 1_000_000 / u64::from(RATE_HZ);
        if act.status.contains(StatusFlags::BIAS_CALIBRATING) {
            // The robot stands on the rig's stand while the DUT estimates its gyro bias.
            assert_eq!(act.motor_left_mv, 0);
            continue;
        }
        let push = script.push_at(t_run, params.d);
        let v = f64::from(act.motor_left_mv) * 1e-3;
        let step = plant
            .step(
                &mut state,
                dt,
                &Input {
                    push,
                    ..Input::voltage(v)
                },
            )
            .unwrap();
        kin = step.kinematics;
        out.fd.push((push.force_n, f64::from(act.fd_hat_mn) * 1e-3));
        out.saturated_samples += usize::from(act.status.contains(StatusFlags::SATURATED));
        out.max_tilt_rad = out.max_tilt_rad.max(state.theta.abs());
        out.min_phi = out.min_phi.min(state.phi);
        out.fell |= state.fallen;
        t_run += dt;
        k += 1;
    }
    out.final_phi = state.phi;
    out
}

const NO_PUSH: &str = "[]";
const PUSH_50N: &str =
    r#"[{"type": "half_sine", "start_s": 1.0, "duration_s": 1.0, "peak_n": 50}]"#;

fn hfmc(enabled: bool) -> Configure {
    Configure {
        hfmc_enabled: Some(enabled),
        h_gain_urad_per_ns: Some(-400_000),
        dead_zone: Some(DeadZone {
            lower_mn: 5_000,
            upper_mn: 15_000,
        }),
        ..Configure::default()
    }
}

#[test]
fn stands_upright_from_a_small_initial_tilt() {
    let out = run(NO_PUSH, Some(hfmc(false)), PlantState::tilted(0.05), 5.0, 1);
    assert!(!out.fell);
    assert!(out.max_tilt_rad < 0.08, "max tilt {}", out.max_tilt_rad);
    assert!(
        out.final_phi.abs() < 0.05,
        "returns home: phi {}",
        out.final_phi
    );
}

#[test]
fn without_hfmc_the_50n_push_exceeds_the_20_degree_bound() {
    let out = run(PUSH_50N, Some(hfmc(false)), PlantState::default(), 5.0, 2);
    let peak_deg = out.max_tilt_rad.to_degrees();
    // Reference: about 31 deg with true-state feedback; sensing adds a little.
    assert!(peak_deg > 20.0, "peak {peak_deg} deg");
    assert!(peak_deg < 45.0, "peak {peak_deg} deg");
}

#[test]
fn with_hfmc_the_robot_yields_and_stays_inside_the_bound() {
    let out = run(PUSH_50N, Some(hfmc(true)), PlantState::default(), 6.0, 3);
    assert!(!out.fell);
    assert!(
        out.max_tilt_rad < 0.3,
        "peak pitch {} rad",
        out.max_tilt_rad
    );
    assert!(out.max_tilt_rad.to_degrees() < 20.0);
    // F_d > 0 points toward -x: the robot yields backward (reference: about -10 rad).
    assert!(
        out.min_phi < -5.0 && out.min_phi > -20.0,
        "wheel travel {} rad",
        out.min_phi
    );
}

#[test]
fn the_disturbance_estimate_tracks_a_static_force() {
    let staircase = r#"[{"type": "step", "start_s": 2.0, "force_n": 9.81}]"#;
    let out = run(staircase, Some(hfmc(false)), PlantState::default(), 5.0, 4);
    // Last second: steady state, the observer has converged (pole 20/s).
    let tail = &out.fd[out.fd.len() - 1000..];
    let mean = tail.iter().map(|(_, hat)| hat).sum::<f64>() / tail.len() as f64;
    assert!(
        (mean - 9.81).abs() < 0.5,
        "mean estimate {mean} N for 9.81 N"
    );
    let before = &out.fd[500..2000];
    let mean0 = before.iter().map(|(_, hat)| hat).sum::<f64>() / before.len() as f64;
    assert!(mean0.abs() < 0.5, "no push, estimate {mean0} N");
}

#[test]
fn the_default_configuration_is_hfmc_on() {
    let defaults = BuildOptions::default();
    assert_eq!(defaults.hfmc, HfmcConfig::default());
    assert!(defaults.hfmc.enabled && defaults.hfmc.h < 0.0);
    let out = run(PUSH_50N, None, PlantState::default(), 6.0, 5);
    assert!(!out.fell && out.max_tilt_rad < 0.3);
}

#[test]
fn accelerometer_compensation_is_on_in_the_reference_build() {
    let spec = reference::firmware_spec(&Params::reference(), &BuildOptions::default()).unwrap();
    assert_eq!(spec.sensing.wheel_radius_m, Params::reference().r);
}
