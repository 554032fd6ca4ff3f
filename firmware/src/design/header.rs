//! A C header for the TMS320F2808 build (fixed-point C28x, no FPU) with the design's gains.
//!
//! # Fixed-point formats
//!
//! Every quantity is an `int32_t` in a Q format (value = integer / 2^frac_bits), chosen per
//! quantity by [`QFormat::for_values`]: the largest |value| gets **one spare integer bit** of
//! headroom (|v| < 2^(31 - frac) / 2), so a design that moves a gain by up to 2x still fits
//! the same format, and the rest of the 31 magnitude bits go to the fraction, capped at Q30
//! (IQmath's finest). For the default design that is Q22 for K_d (|K_theta| ~ 128, resolution
//! 2.4e-7), Q30 for a_z (0.98), and so on; the header states each format and its actual
//! worst quantization error, absolute and relative to the largest entry.
//!
//! The C28x multiplies 32 x 32 -> 64 bits (`__IQmpy`, `IQNmpy`): a product of a Qa gain and a
//! Qb signal is shifted right by a to stay in Qb. Nothing here assumes a particular signal
//! format; the firmware chooses those.
//!
//! # Content
//!
//! Everything design-dependent that the fixed-point firmware needs, so that a header designed
//! for any `--params` builds a C firmware for that robot with nothing parameter-specific
//! elsewhere (the C side keeps only pure math constants: 2 pi, CORDIC tables):
//! - the gains: K_d, the observer's L, g_y, a_z, g_u at the design pole and rate, V_max;
//! - the unit-pole observer bases of all three choices (`WIPRIG_OBS_<CHOICE>_L1`, `_L1A`,
//!   `_L1B`; [`ObserverBasis`](crate::controller::ObserverBasis)), from which the firmware
//!   computes the coefficients for any pole and choice `Configure` asks for;
//! - the firmware settings, through [`reference::firmware_spec`] so they are what the Rust
//!   firmware runs: the wheel radius r and push height d, the complementary / encoder-rate /
//!   axle-acceleration filter time constants, the gyro-bias sample count, the encoder signs and
//!   the HFMC defaults (enabled, H, dead zone). [`c_header`] takes [`BuildOptions::default`]'s;
//!   [`c_header_with`] other options.
//!
//! # Form
//!
//! Only macros (no objects), so including the header never defines storage or triggers
//! unused-variable warnings: per array `NAME_QBITS`, `NAME_Q` (a brace initializer of
//! `int32_t`s for `static const int32_t x[4] = NAME_Q;`) and one `NAME_Q<i>` per entry;
//! per scalar `NAME_QBITS` and `NAME_Q`. The double values are `NAME_F` macros under
//! `#ifdef WIPRIG_DESIGN_FLOAT` (for host builds and for reference). The output is
//! deterministic (no timestamp), so regenerating an unchanged design gives an identical file.
//! It compiles with `gcc -std=c99 -pedantic -Wall -Wextra -Werror` (tested).

use super::Design;
use crate::reference::{self, BuildOptions};
use core::fmt::Write;

/// A Q format for one quantity and what it costs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QFormat {
    /// Fraction bits: value = integer / 2^frac_bits.
    pub frac_bits: u32,
    /// Largest |value| the format was chosen for.
    pub max_abs: f64,
    /// Worst |value - integer / 2^frac_bits| over the values.
    pub max_error: f64,
}

impl QFormat {
    /// Finest format at most Q30 that keeps one spare integer bit above the largest |value|.
    pub fn for_values(values: &[f64]) -> Self {
        let max_abs = values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let frac_bits = if max_abs > 0.0 {
            // Integer bits so that 2 max_abs < 2^int_bits.
            let int_bits = (2.0 * max_abs).log2().floor() as i64 + 1;
            (31 - int_bits.max(1)).clamp(0, 30) as u32
        } else {
            30
        };
        let max_error = values
            .iter()
            .map(|&v| (v - f64::from(Self::quantize(v, frac_bits)) / scale(frac_bits)).abs())
            .fold(0.0, f64::max);
        Self {
            frac_bits,
            max_abs,
            max_error,
        }
    }

    /// round(v 2^frac_bits), saturated to int32.
    pub fn quantize(v: f64, frac_bits: u32) -> i32 {
        let q = (v * scale(frac_bits)).round();
        q.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    fn describe(&self) -> String {
        let rel = if self.max_abs > 0.0 {
            self.max_error / self.max_abs
        } else {
            0.0
        };
        format!(
            "Q{} (resolution {:.3e}, range +-{:.4e}; max |x| = {:.6e}, max quantization error {:.3e} = {:.3e} relative)",
            self.frac_bits,
            1.0 / scale(self.frac_bits),
            2f64.powi(31 - self.frac_bits as i32),
            self.max_abs,
            self.max_error,
            rel
        )
    }
}

fn scale(frac_bits: u32) -> f64 {
    2f64.powi(frac_bits as i32)
}

/// A C double literal that round-trips (17 significant digits).
fn c_double(v: f64) -> String {
    // `+ 0.0` turns -0.0 into 0.0.
    format!("{:.16e}", v + 0.0)
}

/// A C int32_t constant expression (long is at least 32 bits in C99, 32 on the C28x).
fn c_int(v: i32) -> String {
    format!("((int32_t){v}L)")
}

/// Renders the design as a C99 header (see the module docs), with the firmware settings of
/// the Rust firmware's defaults ([`BuildOptions::default`]'s HFMC and sensing settings).
pub fn c_header(design: &Design) -> String {
    c_header_with(design, &BuildOptions::default())
}

/// Renders the design as a C99 header with the HFMC and sensing settings of `opts` (its
/// `design` field is ignored: the design is `design`'s own spec).
///
/// The settings go through [`reference::firmware_spec`], so the header carries exactly what
/// the Rust firmware built for `design.params` runs with: the observer bases of all three
/// choices, r, d, the filter constants and the HFMC defaults. Should that fail (it cannot for a
/// design that succeeded, short of a parameter set whose push is unobservable through one of the
/// choices), the header says so with `#error` instead of compiling to a wrong controller.
pub fn c_header_with(design: &Design, opts: &BuildOptions) -> String {
    let opts = BuildOptions {
        design: design.spec,
        ..*opts
    };
    let fw = reference::firmware_spec(&design.params, &opts);
    let mut h = String::new();
    let s = &design.spec;
    let poles: Vec<String> = design
        .closed_loop_poles
        .iter()
        .map(|p| format!("{:.4}{:+.4}i", p.re, p.im))
        .collect();
    let dpoles: Vec<String> = design
        .discrete_closed_loop_poles
        .iter()
        .map(|p| format!("|{:.6}|", p.abs))
        .collect();
    let _ = writeln!(h, "/*");
    let _ = writeln!(
        h,
        " * wiprig controller design: generated by wiprig-firmware {} (design::c_header).",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(h, " * Do not edit: regenerate with the design tools.");
    let _ = writeln!(h, " *");
    let _ = writeln!(
        h,
        " * Spec: Q = diag({}), R = {}, rate = {} Hz (T = {} s),",
        s.q.map(|v| format!("{v}")).join(", "),
        s.r,
        s.rate_hz,
        s.period()
    );
    let _ = writeln!(
        h,
        " *       observer pole = {} rad/s, observer gain = {}.",
        s.observer_pole, s.observer_gain
    );
    let _ = writeln!(h, " * Params: {}", design.params);
    let _ = writeln!(
        h,
        " * Continuous closed loop: poles {}; CARE residual {:.2e} (relative).",
        poles.join(", "),
        design.residual
    );
    let _ = writeln!(
        h,
        " * Discrete closed loop |z|: {}; DARE residual {:.2e} (relative).",
        dpoles.join(", "),
        design.dare_residual
    );
    let _ = writeln!(h, " *");
    let _ = writeln!(
        h,
        " * Conventions: x = [phi, phi_dot, theta, theta_dot] (rad, rad/s), u = V (volts),"
    );
    let _ = writeln!(
        h,
        " * u[k] = -K_D . x[k]; observer z[k+1] = A_Z z[k] + G_Y . y[k] + G_U u[k],"
    );
    let _ = writeln!(
        h,
        " * F_hat[k] = z[k] + L . y[k] (N, positive toward -x), y = x, u = applied voltage."
    );
    let _ = writeln!(
        h,
        " * Fixed point: value = integer / 2^QBITS; each quantity states its format below."
    );
    let _ = writeln!(
        h,
        " * Define WIPRIG_DESIGN_FLOAT for the double values (NAME_F)."
    );
    let _ = writeln!(
        h,
        " * Besides the gains, the header carries every other design-dependent constant of the"
    );
    let _ = writeln!(
        h,
        " * firmware (reference::firmware_spec): the unit-pole observer bases of all three choices,"
    );
    let _ = writeln!(
        h,
        " * r and d, the sensing filter constants and the HFMC defaults."
    );
    let _ = writeln!(h, " */");
    let _ = writeln!(h, "#ifndef WIPRIG_DESIGN_H");
    let _ = writeln!(h, "#define WIPRIG_DESIGN_H");
    let _ = writeln!(h);
    let _ = writeln!(h, "#include <stdint.h>");
    let _ = writeln!(h);
    let fw = match fw {
        Ok(fw) => fw,
        Err(e) => {
            let why = e.to_string().replace(['"', '\\', '\n'], " ");
            let _ = writeln!(
                h,
                "#error \"wiprig design: no firmware description for these parameters: {why}\""
            );
            let _ = writeln!(h);
            let _ = writeln!(h, "#endif /* WIPRIG_DESIGN_H */");
            return h;
        }
    };
    let _ = writeln!(
        h,
        "#define WIPRIG_DESIGN_RATE_HZ {}L",
        s.rate_hz.round() as i64
    );
    let _ = writeln!(
        h,
        "#define WIPRIG_DESIGN_PERIOD_US {}L",
        (s.period() * 1e6).round() as i64
    );
    let _ = writeln!(
        h,
        "#define WIPRIG_DESIGN_OBSERVER_CHOICE {} /* 0 moment, 1 min-norm, 2 wheel-row: {} */",
        s.observer_gain.index(),
        s.observer_gain
    );
    let _ = writeln!(h);

    let mut floats = String::new();
    let obs = &design.observer.discrete;
    let arrays: [(&str, &str, [f64; 4]); 4] = [
        (
            "K_D",
            "discrete LQR gain at the firmware rate (V per state unit)",
            design.k_d,
        ),
        (
            "K",
            "continuous LQR gain, reference only (V per state unit)",
            design.k,
        ),
        ("OBS_L", "observer output gain L (N per state unit)", obs.l),
        (
            "OBS_G_Y",
            "observer z input gain on y (N per state unit per step)",
            obs.g_y,
        ),
    ];
    for (name, what, v) in &arrays {
        emit_array(&mut h, &mut floats, name, what, v);
    }
    let scalars: [(&str, &str, f64); 5] = [
        ("OBS_A_Z", "observer z decay per step, exp(-p T)", obs.a_z),
        (
            "OBS_G_U",
            "observer z input gain on the applied voltage (N per V per step)",
            obs.g_u,
        ),
        ("OBS_POLE", "observer pole p (rad/s)", obs.pole),
        ("PERIOD_S", "sample period T (s)", s.period()),
        (
            "V_MAX",
            "battery voltage: commands saturate at +-V_MAX (V)",
            design.params.V_max,
        ),
    ];
    for (name, what, v) in &scalars {
        emit_scalar(&mut h, &mut floats, name, what, *v);
    }

    // The unit-pole bases, so that the firmware places any pole of any choice at any rate
    // (ObserverBasis::coefficients): L = p L1, g_y = -(1 - a_z)(p L1 + L1 A), g_u = -(1 - a_z) L1 B.
    let _ = writeln!(
        h,
        "/* ---- Unit-pole observer bases (ObserverBasis, L1 W = 1), per choice: L = p L1,"
    );
    let _ = writeln!(
        h,
        " * a_z = exp(-p T), g_y = -(1 - a_z)(p L1 + L1 A), g_u = -(1 - a_z) L1 B, for any pole p. */"
    );
    let _ = writeln!(h);
    for basis in &fw.observers {
        let tag = basis.choice.as_str().replace('-', "_").to_uppercase();
        let c = basis.choice.as_str();
        emit_array(
            &mut h,
            &mut floats,
            &format!("OBS_{tag}_L1"),
            &format!("{c} observer: unit-pole gain L1 (N s per state unit)"),
            &basis.l1,
        );
        emit_array(
            &mut h,
            &mut floats,
            &format!("OBS_{tag}_L1A"),
            &format!("{c} observer: L1 A (N per state unit)"),
            &basis.l1_a,
        );
        emit_scalar(
            &mut h,
            &mut floats,
            &format!("OBS_{tag}_L1B"),
            &format!("{c} observer: L1 B (N per V)"),
            basis.l1_b,
        );
    }

    let sensing = &fw.sensing;
    let hfmc = &fw.defaults.hfmc;
    let _ = writeln!(
        h,
        "/* ---- Firmware settings (reference::firmware_spec: SensingConfig, HfmcConfig, params) ---- */"
    );
    let _ = writeln!(h);
    let _ = writeln!(
        h,
        "/* Samples averaged at start for the gyro bias (SensingConfig.bias_calibration_samples). */"
    );
    let _ = writeln!(
        h,
        "#define WIPRIG_BIAS_CALIBRATION_SAMPLES {}L",
        sensing.bias_calibration_samples
    );
    let _ = writeln!(
        h,
        "/* Encoder signs, left and right (SensingConfig.encoder_sign): +1 or -1. */"
    );
    for (name, v) in [
        ("LEFT", sensing.encoder_sign[0]),
        ("RIGHT", sensing.encoder_sign[1]),
    ] {
        if v == 1.0 || v == -1.0 {
            let _ = writeln!(h, "#define WIPRIG_ENCODER_SIGN_{name} {}", v as i32);
        } else {
            let _ = writeln!(
                h,
                "#error \"wiprig design: encoder sign {name} is {v}, the firmware takes +1 or -1\""
            );
        }
    }
    let _ = writeln!(
        h,
        "/* HFMC on at power-up (HfmcConfig.enabled; Configure may switch it). */"
    );
    let _ = writeln!(h, "#define WIPRIG_HFMC_ENABLED {}", i32::from(hfmc.enabled));
    let _ = writeln!(h);
    let settings: [(&str, &str, f64); 8] = [
        (
            "WHEEL_RADIUS",
            "wheel radius r (m), for the accelerometer's axle-acceleration compensation",
            sensing.wheel_radius_m,
        ),
        (
            "PUSH_HEIGHT",
            "push height d above the axle (m), where F_hat acts",
            fw.push_height_m,
        ),
        (
            "COMPLEMENTARY_TAU_S",
            "complementary-filter time constant (s)",
            sensing.complementary_tau_s,
        ),
        (
            "RATE_FILTER_TAU_S",
            "encoder-rate low-pass time constant (s)",
            sensing.rate_filter_tau_s,
        ),
        (
            "AXLE_ACCEL_TAU_S",
            "axle-acceleration low-pass time constant (s)",
            sensing.axle_accel_tau_s,
        ),
        (
            "HFMC_H",
            "HFMC default gain H (rad per N s): phi_ref = H integral(deadzone(F_hat)) dt",
            hfmc.h,
        ),
        (
            "HFMC_DEAD_ZONE_LOWER",
            "HFMC default dead zone, lower edge (N)",
            hfmc.dead_zone_lower_n,
        ),
        (
            "HFMC_DEAD_ZONE_UPPER",
            "HFMC default dead zone, upper edge (N)",
            hfmc.dead_zone_upper_n,
        ),
    ];
    for (name, what, v) in &settings {
        emit_scalar(&mut h, &mut floats, name, what, *v);
    }

    let _ = writeln!(h, "#ifdef WIPRIG_DESIGN_FLOAT");
    h.push_str(&floats);
    let _ = writeln!(h, "#endif /* WIPRIG_DESIGN_FLOAT */");
    let _ = writeln!(h);
    let _ = writeln!(h, "#endif /* WIPRIG_DESIGN_H */");
    h
}

/// `NAME_QBITS`, `NAME_Q` (a brace initializer) and `NAME_Q<i>`, with the doubles to `floats`.
fn emit_array(h: &mut String, floats: &mut String, name: &str, what: &str, v: &[f64; 4]) {
    let f = QFormat::for_values(v);
    let q: Vec<i32> = v
        .iter()
        .map(|&x| QFormat::quantize(x, f.frac_bits))
        .collect();
    let _ = writeln!(h, "/* {what}: {} */", f.describe());
    let _ = writeln!(h, "#define WIPRIG_{name}_QBITS {}", f.frac_bits);
    let items: Vec<String> = q.iter().map(|&x| c_int(x)).collect();
    let _ = writeln!(h, "#define WIPRIG_{name}_Q {{ {} }}", items.join(", "));
    for (i, (&qi, &vi)) in q.iter().zip(v.iter()).enumerate() {
        let _ = writeln!(
            h,
            "#define WIPRIG_{name}_Q{i} {} /* {} */",
            c_int(qi),
            c_double(vi)
        );
    }
    let _ = writeln!(h);
    let fl: Vec<String> = v.iter().map(|&x| c_double(x)).collect();
    let _ = writeln!(floats, "#define WIPRIG_{name}_F {{ {} }}", fl.join(", "));
    for (i, &vi) in v.iter().enumerate() {
        let _ = writeln!(floats, "#define WIPRIG_{name}_F{i} ({})", c_double(vi));
    }
}

/// `NAME_QBITS` and `NAME_Q`, with the double to `floats`.
fn emit_scalar(h: &mut String, floats: &mut String, name: &str, what: &str, v: f64) {
    let f = QFormat::for_values(&[v]);
    let _ = writeln!(h, "/* {what}: {} */", f.describe());
    let _ = writeln!(h, "#define WIPRIG_{name}_QBITS {}", f.frac_bits);
    let _ = writeln!(
        h,
        "#define WIPRIG_{name}_Q {} /* {} */",
        c_int(QFormat::quantize(v, f.frac_bits)),
        c_double(v)
    );
    let _ = writeln!(h);
    let _ = writeln!(floats, "#define WIPRIG_{name}_F ({})", c_double(v));
}

#[cfg(test)]
mod tests {
    //! The header against the C compiler: it must compile warning-free under
    //! `-std=c99 -pedantic -Wall -Wextra -Werror`, and its fixed-point and double macros must
    //! decode to the design's values (a C program prints them back).
    use super::*;
    use crate::controller::{HfmcConfig, SensingConfig};
    use crate::design::DesignSpec;
    use wiprig_plant_emulator::Params;

    #[test]
    fn header_carries_the_build_options_settings() {
        let d = crate::design::design(&Params::reference(), &DesignSpec::default()).unwrap();
        let mut opts = BuildOptions::default();
        opts.hfmc.enabled = false;
        opts.hfmc.h = -0.25;
        opts.sensing.complementary_tau_s = 1.5;
        opts.sensing.encoder_sign = [1.0, -1.0];
        opts.sensing.bias_calibration_samples = 500;
        let h = c_header_with(&d, &opts);
        for line in [
            "#define WIPRIG_HFMC_ENABLED 0",
            "#define WIPRIG_HFMC_H_F (-2.5000000000000000e-1)",
            "#define WIPRIG_COMPLEMENTARY_TAU_S_F (1.5000000000000000e0)",
            "#define WIPRIG_ENCODER_SIGN_LEFT 1",
            "#define WIPRIG_ENCODER_SIGN_RIGHT -1",
            "#define WIPRIG_BIAS_CALIBRATION_SAMPLES 500L",
            // From the design, not from opts.design.
            "#define WIPRIG_DESIGN_OBSERVER_CHOICE 0",
        ] {
            assert!(h.contains(line), "missing {line:?}");
        }
        assert!(!h.contains("#error"));
        // The defaults are the Rust firmware's own.
        let h = c_header(&d);
        assert!(h.contains("#define WIPRIG_HFMC_ENABLED 1"));
        assert!(h.contains("#define WIPRIG_HFMC_H_F (-4.0000000000000002e-1)"));
        // A sign the fixed-point firmware cannot apply is a compile error, not a wrong build.
        opts.sensing.encoder_sign = [0.5, 1.0];
        assert!(c_header_with(&d, &opts).contains("#error \"wiprig design: encoder sign LEFT"));
    }

    #[test]
    fn q_formats_keep_one_bit_of_headroom() {
        let f = QFormat::for_values(&[0.98]);
        assert_eq!(f.frac_bits, 30);
        let f = QFormat::for_values(&[-128.1, 3.0]);
        assert_eq!(f.frac_bits, 22);
        assert!(f.max_error <= 0.5 / (1u64 << 22) as f64);
        assert_eq!(QFormat::for_values(&[1.0]).frac_bits, 29);
    }

    #[test]
    fn c_header_compiles_and_decodes_with_gcc() {
        let gcc = std::process::Command::new("gcc").arg("--version").output();
        if gcc.map(|o| !o.status.success()).unwrap_or(true) {
            println!("note: gcc not found; skipping the C header compile test");
            return;
        }
        let d = crate::design::design(&Params::reference(), &DesignSpec::default()).unwrap();
        let header = c_header(&d);
        assert!(
            header.contains("#ifndef WIPRIG_DESIGN_H")
                && header.contains("Q = diag(100, 7.3, 1, 1)")
        );
        let dir = std::env::temp_dir().join(format!("wiprig-design-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("wiprig_design.h"), &header).unwrap();
        // Includes the header without using it (must not warn), and a program printing the decoded
        // fixed-point values next to the doubles.
        std::fs::write(
            dir.join("only.c"),
            "#include \"wiprig_design.h\"\nint wiprig_dummy(void) { return 0; }\n",
        )
        .unwrap();
        // Every fixed-point entry as "decoded double qbits", in the order of `want` below.
        let fw = reference::firmware_spec(&d.params, &BuildOptions::default()).unwrap();
        let mut entries: Vec<(String, Vec<f64>)> = vec![
            ("K_D".into(), d.k_d.to_vec()),
            ("OBS_G_Y".into(), d.observer.discrete.g_y.to_vec()),
            ("OBS_L".into(), d.observer.discrete.l.to_vec()),
            ("OBS_A_Z".into(), vec![d.observer.discrete.a_z]),
            ("OBS_G_U".into(), vec![d.observer.discrete.g_u]),
        ];
        for b in &fw.observers {
            let tag = b.choice.as_str().replace('-', "_").to_uppercase();
            entries.push((format!("OBS_{tag}_L1"), b.l1.to_vec()));
            entries.push((format!("OBS_{tag}_L1A"), b.l1_a.to_vec()));
            entries.push((format!("OBS_{tag}_L1B"), vec![b.l1_b]));
        }
        let hfmc = HfmcConfig::default();
        let sensing = SensingConfig::default();
        for (name, v) in [
            ("WHEEL_RADIUS", d.params.r),
            ("PUSH_HEIGHT", d.params.d),
            ("COMPLEMENTARY_TAU_S", sensing.complementary_tau_s),
            ("RATE_FILTER_TAU_S", sensing.rate_filter_tau_s),
            ("AXLE_ACCEL_TAU_S", sensing.axle_accel_tau_s),
            ("HFMC_H", hfmc.h),
            ("HFMC_DEAD_ZONE_LOWER", hfmc.dead_zone_lower_n),
            ("HFMC_DEAD_ZONE_UPPER", hfmc.dead_zone_upper_n),
            ("V_MAX", d.params.V_max),
        ] {
            entries.push((name.into(), vec![v]));
        }
        let mut prog = String::from(
            "#include <stdio.h>\n#include \"wiprig_design.h\"\n\
             #define ROW(q, f, bits) printf(\"%.17g %.17g %d\\n\", (q) / (double)(1LL << (bits)), (f), (bits))\n\
             int main(void) {\n    int i;\n",
        );
        for (name, v) in &entries {
            if v.len() == 4 {
                let _ = writeln!(
                    prog,
                    "    {{ static const int32_t q[4] = WIPRIG_{name}_Q; \
                     static const double f[4] = WIPRIG_{name}_F; \
                     for (i = 0; i < 4; i++) ROW(q[i], f[i], WIPRIG_{name}_QBITS); }}"
                );
            } else {
                let _ = writeln!(
                    prog,
                    "    ROW(WIPRIG_{name}_Q, WIPRIG_{name}_F, WIPRIG_{name}_QBITS);"
                );
            }
        }
        let _ = writeln!(
            prog,
            "    printf(\"%ld %d %d %d\\n\", (long)WIPRIG_BIAS_CALIBRATION_SAMPLES, \
             WIPRIG_ENCODER_SIGN_LEFT, WIPRIG_ENCODER_SIGN_RIGHT, WIPRIG_HFMC_ENABLED);\n    \
             return 0;\n}}"
        );
        std::fs::write(dir.join("prog.c"), prog).unwrap();
        let flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"];
        for (src, extra) in [
            ("only.c", None),
            ("only.c", Some("-DWIPRIG_DESIGN_FLOAT")),
            ("wiprig_design.h", None),
        ] {
            let mut cmd = std::process::Command::new("gcc");
            cmd.current_dir(&dir).args(flags).arg("-c");
            if src.ends_with(".h") {
                cmd.args(["-x", "c", "-o", "header.o"]);
            }
            cmd.args(extra).arg(src);
            let out = cmd.output().unwrap();
            assert!(
                out.status.success(),
                "gcc {src}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let out = std::process::Command::new("gcc")
            .current_dir(&dir)
            .args(flags)
            .args(["-DWIPRIG_DESIGN_FLOAT", "-o", "prog", "prog.c"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "gcc prog.c: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let run = std::process::Command::new(dir.join("prog"))
            .output()
            .unwrap();
        let text = String::from_utf8(run.stdout).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        let ints = lines.pop().unwrap();
        assert_eq!(
            ints,
            format!(
                "{} {} {} {}",
                sensing.bias_calibration_samples,
                sensing.encoder_sign[0],
                sensing.encoder_sign[1],
                u8::from(hfmc.enabled)
            )
        );
        let want: Vec<(&str, f64)> = entries
            .iter()
            .flat_map(|(name, v)| v.iter().map(move |&x| (name.as_str(), x)))
            .collect();
        assert_eq!(lines.len(), want.len());
        for (line, (name, w)) in lines.iter().zip(want) {
            let t: Vec<f64> = line
                .split_whitespace()
                .map(|v| v.parse::<f64>().unwrap())
                .collect();
            let (fixed, float, bits) = (t[0], t[1], t[2] as u32);
            assert_eq!(float, w, "{name}: the double macro must round-trip");
            // Within half an LSB of its format (the design's value, rounded once).
            let lsb = 1.0 / scale(bits);
            assert!(
                (fixed - w).abs() <= 0.5 * lsb * (1.0 + 1e-9),
                "{name}: fixed {fixed} vs {w} (Q{bits})"
            );
            assert!(
                w.abs() < 0.5 * scale(31 - bits),
                "{name}: {w} must keep one spare integer bit in Q{bits}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
