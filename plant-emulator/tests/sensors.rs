//! Sensor emulation at the raw level: encoder counts and wrap, accelerometer physics, gyro
//! quantization/saturation/bias, noise statistics, reproducibility and config validation.

use std::f64::consts::TAU;

use wiprig_plant_emulator::Kinematics;
use wiprig_plant_emulator::sensors::{
    EncoderMounting, RawSensors, SensorConfig, SensorContext, Sensors, Wheel, quantize,
    specific_force_body, tilt_from_specific_force, unwrap_counts, white_noise_sigma,
};

const N: f64 = 14.0;
const R: f64 = 0.15;
const G: f64 = 9.81;

fn ctx() -> SensorContext {
    SensorContext {
        n_gear: N,
        r_m: R,
        g_m_s2: G,
        sample_rate_hz: 1000.0,
    }
}

fn at(phi: f64, theta: f64) -> Kinematics {
    Kinematics {
        phi,
        theta,
        ..Kinematics::default()
    }
}

/// A deterministic, irregular sweep of angles (rad), both signs, not aligned to the count grid.
fn angle_sweep() -> Vec<f64> {
    (-2000..=2000)
        .map(|i| f64::from(i) * 0.0137 + 0.3 * (f64::from(i) * 0.71).sin())
        .collect()
}

#[test]
fn encoder_counts_reproduce_wheel_angle_within_one_count_both_mountings() {
    for mounting in [EncoderMounting::Motor, EncoderMounting::Wheel] {
        let mut cfg = SensorConfig::noiseless();
        cfg.encoder.mounting = mounting;
        let cpr = f64::from(cfg.encoder.counts_per_rev);
        let ratio = if mounting == EncoderMounting::Motor {
            N
        } else {
            1.0
        };
        let one_count = TAU / (cpr * ratio);
        assert_eq!(cfg.encoder.rad_per_count(N), one_count);
        let mut s = Sensors::new(cfg, 1).unwrap();
        for &phi in &angle_sweep() {
            for theta in [-0.4, -0.05, 0.0, 0.12, 0.35] {
                let raw = s.sample(&at(phi, theta), &ctx());
                assert_eq!(
                    raw.enc_left, raw.enc_right,
                    "planar plant: both wheels agree"
                );
                let phi_rec = f64::from(raw.enc_left) * one_count + theta;
                // The decoder floors: the reading lags by less than one count, never leads.
                let err = phi - phi_rec;
                assert!(
                    (-1e-9..one_count + 1e-9).contains(&err),
                    "{mounting:?} phi={phi} theta={theta}: err {err} (one count {one_count})"
                );
                let rel = cfg
                    .encoder
                    .relative_angle_rad(Wheel::Left, i64::from(raw.enc_left), N);
                assert!(((phi - theta) - rel).abs() <= one_count + 1e-9);
            }
        }
    }
}

#[test]
fn encoder_measures_relative_angle_and_gear() {
    let cfg = SensorConfig::noiseless();
    let mut s = Sensors::new(cfg, 0).unwrap();
    // Body and wheel turn together: the encoder on the body sees nothing.
    let raw = s.sample(&at(0.3, 0.3), &ctx());
    assert!(
        raw.enc_left == 0 || raw.enc_left == -1,
        "got {}",
        raw.enc_left
    );
    // One wheel revolution relative to the body = n motor revolutions = n * cpr counts.
    let raw = s.sample(&at(TAU + 1e-9, 0.0), &ctx());
    assert_eq!(raw.enc_left, 14 * 4096);
}

#[test]
fn encoder_invert_and_offset() {
    let mut cfg = SensorConfig::noiseless();
    cfg.encoder.right.invert = true;
    cfg.encoder.left.offset_counts = 1000;
    cfg.encoder.right.offset_counts = -7;
    let mut s = Sensors::new(cfg, 0).unwrap();
    let one_count = cfg.encoder.rad_per_count(N);
    for &phi in &angle_sweep() {
        let raw = s.sample(&at(phi, 0.1), &ctx());
        for (wheel, c) in [(Wheel::Left, raw.enc_left), (Wheel::Right, raw.enc_right)] {
            let rel = cfg.encoder.relative_angle_rad(wheel, i64::from(c), N);
            assert!(
                ((phi - 0.1) - rel).abs() <= one_count + 1e-9,
                "{wheel:?} phi={phi}"
            );
        }
    }
    let raw = s.sample(&at(1.0, 0.0), &ctx());
    assert!(raw.enc_left > 1000 && raw.enc_right < -7, "{raw:?}");
    let scales = cfg.scales(N);
    assert_eq!(
        (scales.encoder_left_sign, scales.encoder_right_sign),
        (1, -1)
    );
}

#[test]
fn encoder_wraps_as_i32_and_unwraps_by_differences() {
    let mut cfg = SensorConfig::noiseless();
    cfg.encoder.left.offset_counts = i64::from(i32::MAX) - 50_000;
    cfg.encoder.right.offset_counts = i64::from(i32::MIN) + 50_000;
    cfg.encoder.right.invert = true;
    let mut s = Sensors::new(cfg, 0).unwrap();
    let first = s.sample(&at(0.0, 0.0), &ctx());
    let (mut ul, mut ur) = (i64::from(first.enc_left), i64::from(first.enc_right));
    let mut wrapped = false;
    for i in 0..=400 {
        let k = at(f64::from(i) * 0.02, 0.0); // 8 rad of wheel = ~73000 counts
        let raw = s.sample(&k, &ctx());
        wrapped |= raw.enc_left < 0;
        ul = unwrap_counts(ul, raw.enc_left);
        ur = unwrap_counts(ur, raw.enc_right);
        assert_eq!([ul, ur], s.encoder_counts(&k, N));
        assert_eq!(raw.enc_left, ul as i32);
    }
    assert!(wrapped, "the sweep must cross i32::MAX");
    assert!(ul > i64::from(i32::MAX) && ur < i64::from(i32::MIN));
}

#[test]
fn accelerometer_at_rest_reads_gravity_only() {
    let cfg = SensorConfig::noiseless();
    let mut s = Sensors::new(cfg, 3).unwrap();
    let lsb = 1.0 / cfg.accel.lsb_per_m_s2;
    for i in -60..=60 {
        let theta = f64::from(i) * 0.02;
        let raw = s.sample(&at(5.0, theta), &ctx());
        let (fx, fz) = (cfg.accel.to_m_s2(raw.acc_x), cfg.accel.to_m_s2(raw.acc_z));
        assert!(
            (fx + G * theta.sin()).abs() <= 0.5 * lsb + 1e-12,
            "theta={theta} fx={fx}"
        );
        assert!(
            (fz - G * theta.cos()).abs() <= 0.5 * lsb + 1e-12,
            "theta={theta} fz={fz}"
        );
        // Half an LSB on each axis moves the angle by at most ~lsb/g.
        let tilt = tilt_from_specific_force(fx, fz);
        assert!((tilt - theta).abs() <= lsb / G, "theta={theta} tilt={tilt}");
    }
}

#[test]
fn accelerometer_under_horizontal_acceleration_reads_theta_minus_a_over_g() {
    let theta = 0.05;
    for a_x in [-2.0, -0.5, 0.3, 1.0, 2.0] {
        let k = Kinematics {
            theta,
            phi_ddot: a_x / R,
            ..Kinematics::default()
        };
        let [fx, fz] = specific_force_body(&k, R, G, 0.25);
        let tilt = tilt_from_specific_force(fx, fz);
        // Exact for pure translation: the specific force is (a_x, g) rotated into the body.
        assert!((tilt - (theta - (a_x / G).atan())).abs() < 1e-12);
        // First order, as the firmware's complementary filter assumes.
        assert!((tilt - (theta - a_x / G)).abs() < 0.4 * (a_x / G).abs().powi(3) + 1e-12);
    }
    // And through the raw path, within quantization.
    let cfg = SensorConfig::noiseless();
    let mut s = Sensors::new(cfg, 0).unwrap();
    let k = Kinematics {
        theta,
        phi_ddot: 1.0 / R,
        ..Kinematics::default()
    };
    let raw = s.sample(&k, &ctx());
    let tilt = tilt_from_specific_force(cfg.accel.to_m_s2(raw.acc_x), cfg.accel.to_m_s2(raw.acc_z));
    assert!(
        (tilt - (theta - (1.0 / G).atan())).abs() < 2e-3,
        "tilt {tilt}"
    );
}

#[test]
fn accelerometer_sees_pitch_acceleration_and_centripetal_terms() {
    let h = 0.25;
    // Upright, pitching: tangential h*theta'' along x_b, centripetal -h*theta'^2 along z_b.
    let k = Kinematics {
        theta_ddot: 4.0,
        theta_dot: 2.0,
        ..Kinematics::default()
    };
    let [fx, fz] = specific_force_body(&k, R, G, h);
    assert!((fx - h * 4.0).abs() < 1e-12);
    assert!((fz - (G - h * 4.0)).abs() < 1e-12);
}

#[test]
fn gyro_noise_free_reads_theta_dot_to_one_lsb_and_saturates() {
    let cfg = SensorConfig::noiseless();
    let mut s = Sensors::new(cfg, 0).unwrap();
    let lsb = 1.0 / cfg.gyro.lsb_per_rad_s;
    for i in -400..=400 {
        let rate = f64::from(i) * 0.0107;
        let k = Kinematics {
            theta_dot: rate,
            ..Kinematics::default()
        };
        let raw = s.sample(&k, &ctx());
        assert!(
            (cfg.gyro.to_rad_s(raw.gyro) - rate).abs() <= lsb,
            "rate {rate}"
        );
    }
    let fast = Kinematics {
        theta_dot: 10.0,
        ..Kinematics::default()
    };
    assert_eq!(s.sample(&fast, &ctx()).gyro, i16::MAX);
    let fast_neg = Kinematics {
        theta_dot: -10.0,
        ..Kinematics::default()
    };
    assert_eq!(s.sample(&fast_neg, &ctx()).gyro, i16::MIN);

    // An analog full-scale tighter than the word, and a narrower word.
    let mut cfg12 = SensorConfig::noiseless();
    cfg12.gyro.full_scale_rad_s = Some(2.0);
    let mut s12 = Sensors::new(cfg12, 0).unwrap();
    assert_eq!(
        s12.sample(&fast, &ctx()).gyro,
        (2.0 * cfg12.gyro.lsb_per_rad_s).round() as i16
    );
    cfg12.gyro.full_scale_rad_s = None;
    cfg12.gyro.bits = 12;
    let mut s12 = Sensors::new(cfg12, 0).unwrap();
    assert_eq!(s12.sample(&fast, &ctx()).gyro, 2047);
    assert_eq!(s12.sample(&fast_neg, &ctx()).gyro, -2048);
}

#[test]
fn gyro_bias_adds() {
    let mut cfg = SensorConfig::noiseless();
    cfg.gyro.bias_rad_s = 0.1;
    let mut s = Sensors::new(cfg, 0).unwrap();
    let k = Kinematics {
        theta_dot: 0.5,
        ..Kinematics::default()
    };
    let got = cfg.gyro.to_rad_s(s.sample(&k, &ctx()).gyro);
    assert!((got - 0.6).abs() <= 1.0 / cfg.gyro.lsb_per_rad_s);
}

#[test]
fn adc_quantization_rounds_and_saturates() {
    assert_eq!(quantize(0.049, 10.0, 12), 0);
    assert_eq!(quantize(0.051, 10.0, 12), 1);
    assert_eq!(quantize(-0.051, 10.0, 12), -1);
    assert_eq!(quantize(1e9, 1.0, 12), 2047);
    assert_eq!(quantize(-1e9, 1.0, 12), -2048);
    assert_eq!(quantize(1e9, 1.0, 16), i16::MAX);
    assert_eq!(quantize(5.0, 1.0, 2), 1);
    assert_eq!(quantize(-5.0, 1.0, 2), -2);
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[test]
fn noise_statistics_match_density_and_bias() {
    let mut cfg = SensorConfig::default();
    cfg.gyro.bias_rad_s = 0.02;
    cfg.accel.bias_x_m_s2 = 0.3;
    cfg.accel.noise_density_m_s2_per_rthz = 0.01; // ~22 LSB: quantization negligible
    let fs = 1000.0;
    let c = SensorContext {
        sample_rate_hz: fs,
        ..ctx()
    };
    let mut s = Sensors::new(cfg, 42).unwrap();
    let n = 100_000;
    let (mut gy, mut ax, mut az) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let raw = s.sample(&Kinematics::default(), &c);
        gy.push(cfg.gyro.to_rad_s(raw.gyro));
        ax.push(cfg.accel.to_m_s2(raw.acc_x));
        az.push(cfg.accel.to_m_s2(raw.acc_z));
    }
    let sg = white_noise_sigma(cfg.gyro.noise_density_rad_s_per_rthz, fs);
    let sa = white_noise_sigma(cfg.accel.noise_density_m_s2_per_rthz, fs);
    assert!((sg - cfg.gyro.noise_density_rad_s_per_rthz * 500f64.sqrt()).abs() < 1e-15);
    let (m, sd) = mean_std(&gy);
    assert!((sd / sg - 1.0).abs() < 0.05, "gyro std {sd} vs {sg}");
    assert!((m - 0.02).abs() < 5.0 * sg / (n as f64).sqrt() + 0.5 / cfg.gyro.lsb_per_rad_s);
    let (m, sd) = mean_std(&ax);
    assert!((sd / sa - 1.0).abs() < 0.05, "accel x std {sd} vs {sa}");
    assert!(
        (m - 0.3).abs() < 5.0 * sa / (n as f64).sqrt() + 1e-3,
        "accel x mean {m}"
    );
    let (m, sd) = mean_std(&az);
    assert!((sd / sa - 1.0).abs() < 0.05, "accel z std {sd} vs {sa}");
    assert!(
        (m - G).abs() < 5.0 * sa / (n as f64).sqrt() + 1e-3,
        "accel z mean {m}"
    );
}

fn run(cfg: SensorConfig, seed: u64) -> Vec<RawSensors> {
    let mut s = Sensors::new(cfg, seed).unwrap();
    (0..2000)
        .map(|i| {
            let t = f64::from(i) * 1e-3;
            let k = Kinematics {
                phi: 3.0 * t,
                theta: 0.1 * (5.0 * t).sin(),
                theta_dot: 0.5 * (5.0 * t).cos(),
                ..Kinematics::default()
            };
            s.sample(&k, &ctx())
        })
        .collect()
}

#[test]
fn same_seed_same_sequence_different_seed_differs() {
    let cfg = SensorConfig::default();
    assert_eq!(run(cfg, 9), run(cfg, 9));
    assert_ne!(run(cfg, 9), run(cfg, 10));
    // Streams are independent: changing the accelerometer leaves the gyro series untouched.
    let mut other = cfg;
    other.accel.noise_density_m_s2_per_rthz = 0.0;
    let gyro = |v: &[RawSensors]| v.iter().map(|r| r.gyro).collect::<Vec<_>>();
    assert_eq!(gyro(&run(cfg, 9)), gyro(&run(other, 9)));
}

type Mutation = fn(&mut SensorConfig);

#[test]
fn invalid_config_rejected_naming_the_field() {
    let cases: &[(&str, Mutation)] = &[
        ("encoder.counts_per_rev", |c| c.encoder.counts_per_rev = 0),
        ("gyro.lsb_per_rad_s", |c| c.gyro.lsb_per_rad_s = 0.0),
        ("gyro.lsb_per_rad_s", |c| c.gyro.lsb_per_rad_s = f64::NAN),
        ("gyro.bits", |c| c.gyro.bits = 1),
        ("gyro.bits", |c| c.gyro.bits = 17),
        ("gyro.bias_rad_s", |c| c.gyro.bias_rad_s = f64::INFINITY),
        ("gyro.noise_density_rad_s_per_rthz", |c| {
            c.gyro.noise_density_rad_s_per_rthz = -1.0
        }),
        ("gyro.full_scale_rad_s", |c| {
            c.gyro.full_scale_rad_s = Some(0.0)
        }),
        ("accel.lsb_per_m_s2", |c| c.accel.lsb_per_m_s2 = -3.0),
        ("accel.bits", |c| c.accel.bits = 0),
        ("accel.mount_height_m", |c| {
            c.accel.mount_height_m = f64::NAN
        }),
        ("accel.noise_density_m_s2_per_rthz", |c| {
            c.accel.noise_density_m_s2_per_rthz = f64::NAN
        }),
        ("accel.full_scale_m_s2", |c| {
            c.accel.full_scale_m_s2 = Some(-1.0)
        }),
    ];
    for &(field, mutate) in cases {
        let mut c = SensorConfig::default();
        mutate(&mut c);
        let err = Sensors::new(c, 0).unwrap_err();
        assert_eq!(err.field, field);
        assert!(err.to_string().contains(field), "{err}");
    }
    assert!(SensorConfig::default().validate().is_ok());
}

#[test]
fn serde_defaults_and_unknown_fields() {
    let c: SensorConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, SensorConfig::default());
    let c: SensorConfig = serde_json::from_str(
        r#"{"encoder": {"mounting": "wheel", "right": {"invert": true}}, "gyro": {"bits": 12}}"#,
    )
    .unwrap();
    assert_eq!(c.encoder.mounting, EncoderMounting::Wheel);
    assert!(c.encoder.right.invert && !c.encoder.left.invert);
    assert_eq!(c.gyro.bits, 12);
    assert_eq!(c.encoder.counts_per_rev, 4096);
    let err =
        serde_json::from_str::<SensorConfig>(r#"{"gyro": {"lsb_per_deg_s": 131}}"#).unwrap_err();
    assert!(err.to_string().contains("lsb_per_deg_s"), "{err}");
    let toml_cfg: SensorConfig = toml::from_str("[accel]\nmount_height_m = 0.3\n").unwrap();
    assert_eq!(toml_cfg.accel.mount_height_m, 0.3);
    // Round trip.
    let text = serde_json::to_string(&SensorConfig::default()).unwrap();
    assert_eq!(
        serde_json::from_str::<SensorConfig>(&text).unwrap(),
        SensorConfig::default()
    );
}

#[test]
fn scales_summary() {
    let c = SensorConfig::default();
    let s = c.scales(N);
    assert_eq!(s.encoder_counts_per_rev, 4096);
    assert!((s.encoder_rad_per_count - TAU / (4096.0 * 14.0)).abs() < 1e-18);
    assert!((s.gyro_rad_s_per_lsb * c.gyro.lsb_per_rad_s - 1.0).abs() < 1e-15);
    assert!((s.accel_m_s2_per_lsb - 0.01).abs() < 1e-15);
    assert_eq!((s.gyro_bits, s.accel_bits), (16, 12));
}
