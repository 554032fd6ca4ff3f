//! Physical parameters of the robot: the paper's Table I plus `V_max` and `g`.
//!
//! The file format (JSON or TOML) uses the paper's symbols as keys, exactly as
//! `M, l_cg, d, I_cg, m, r, J, J_m, b_m, K_t, K_e, R_m, n, V_max, g`, with descriptive aliases
//! (`body_mass_kg`, ...). A file either lists every symbol or names a `base` set (`"reference"`)
//! whose values fill the ones it leaves out: a silently defaulted parameter would make a model
//! validation lie, so leaving one out without a base is an error that names it.

use serde::{Deserialize, Serialize};
use std::fmt;

/// Why a parameter set was refused. Always names the key (the symbol as written in files).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("parameter `{key}`: {reason}")]
    Invalid { key: &'static str, reason: String },
    #[error("parameter `{key}` is missing (give it, or set `base = \"reference\"`)")]
    Missing { key: &'static str },
    #[error("unknown base parameter set `{0}` (known: reference)")]
    UnknownBase(String),
    #[error("cannot parse parameters: {0}")]
    Parse(String),
}

/// The robot's physical parameters, SI units. Field names follow the paper's symbols.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Params {
    /// Mass of the pendulum part (body, incl. the adjustable upper weight), kg.
    pub M: f64,
    /// Axle to the body's centre of gravity, m.
    pub l_cg: f64,
    /// Axle to the point where the push F_d is applied, m (from the axle, not the floor).
    pub d: f64,
    /// Body moment of inertia about its CG, kg m^2.
    pub I_cg: f64,
    /// Mass of one wheel + pulley, kg.
    pub m: f64,
    /// Wheel radius, m.
    pub r: f64,
    /// Inertia of one wheel + pulley, kg m^2.
    pub J: f64,
    /// Motor rotor inertia, kg m^2.
    pub J_m: f64,
    /// Motor viscous friction, N m s/rad (zero allowed: frictionless).
    pub b_m: f64,
    /// Motor torque constant, N m/A.
    pub K_t: f64,
    /// Motor back-EMF constant, V s/rad.
    pub K_e: f64,
    /// Armature + driver + wiring resistance, ohm.
    pub R_m: f64,
    /// Gear (belt) reduction ratio, motor turns per wheel turn.
    pub n: f64,
    /// Battery voltage: the commanded voltage saturates at +-V_max, V.
    pub V_max: f64,
    /// Gravity, m/s^2.
    pub g: f64,
}

/// The on-disk form: every symbol optional so that a `base` can fill gaps; aliases for humans.
#[allow(non_snake_case)]
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParamsFile {
    base: Option<String>,
    #[serde(alias = "body_mass_kg")]
    M: Option<f64>,
    #[serde(alias = "L_cg", alias = "l_CG", alias = "cg_height_m")]
    l_cg: Option<f64>,
    #[serde(alias = "push_height_m")]
    d: Option<f64>,
    #[serde(alias = "I_CG", alias = "body_inertia_kg_m2")]
    I_cg: Option<f64>,
    #[serde(alias = "wheel_mass_kg")]
    m: Option<f64>,
    #[serde(alias = "wheel_radius_m")]
    r: Option<f64>,
    #[serde(alias = "wheel_inertia_kg_m2")]
    J: Option<f64>,
    #[serde(alias = "rotor_inertia_kg_m2")]
    J_m: Option<f64>,
    #[serde(alias = "B_m", alias = "motor_friction_nms")]
    b_m: Option<f64>,
    #[serde(alias = "torque_constant_nm_a")]
    K_t: Option<f64>,
    #[serde(alias = "back_emf_constant_vs")]
    K_e: Option<f64>,
    #[serde(alias = "resistance_ohm")]
    R_m: Option<f64>,
    #[serde(alias = "gear_ratio")]
    n: Option<f64>,
    #[serde(alias = "v_max", alias = "battery_voltage_v")]
    V_max: Option<f64>,
    #[serde(alias = "gravity_m_s2")]
    g: Option<f64>,
    /// Convenience: replace the reference upper weight's mass (kg); updates M, l_cg and I_cg.
    upper_weight_kg: Option<f64>,
}

/// What kind of value a symbol may take; drives validation and its message.
#[derive(Clone, Copy)]
enum Bound {
    Positive,
    NonNegative,
}

impl Params {
    /// The project's assumed reference set (`docs/model.md`): a ~1 m robot with a 14:1
    /// belt reduction and 24 V batteries. The paper publishes no values; these are documented as
    /// assumed and physically consistent.
    pub const fn reference() -> Self {
        Params {
            M: 25.0,
            l_cg: 0.32,
            d: 0.70,
            I_cg: 2.0,
            m: 2.0,
            r: 0.15,
            J: 0.025,
            J_m: 5e-4,
            b_m: 7e-4,
            K_t: 0.07,
            K_e: 0.07,
            R_m: 0.10,
            n: 14.0,
            V_max: 24.0,
            g: 9.81,
        }
    }

    /// A named built-in set.
    pub fn named(name: &str) -> Result<Self, ParamError> {
        match name {
            "reference" => Ok(Self::reference()),
            other => Err(ParamError::UnknownBase(other.to_string())),
        }
    }

    /// Parses a JSON parameter file (see the module docs for the keys).
    pub fn from_json(text: &str) -> Result<Self, ParamError> {
        let file: ParamsFile =
            serde_json::from_str(text).map_err(|e| ParamError::Parse(e.to_string()))?;
        file.resolve()
    }

    /// Parses a TOML parameter file (same keys as JSON).
    pub fn from_toml(text: &str) -> Result<Self, ParamError> {
        let file: ParamsFile =
            toml::from_str(text).map_err(|e| ParamError::Parse(e.to_string()))?;
        file.resolve()
    }

    /// Picks the parser from a file name's extension (`.toml`, otherwise JSON).
    pub fn from_file_contents(name: &str, text: &str) -> Result<Self, ParamError> {
        if name.ends_with(".toml") {
            Self::from_toml(text)
        } else {
            Self::from_json(text)
        }
    }

    /// Every symbol with its value, its file key and the kind of value allowed.
    fn entries(&self) -> [(&'static str, f64, Bound); 15] {
        use Bound::*;
        [
            ("M", self.M, Positive),
            ("l_cg", self.l_cg, Positive),
            ("d", self.d, Positive),
            ("I_cg", self.I_cg, Positive),
            ("m", self.m, Positive),
            ("r", self.r, Positive),
            ("J", self.J, Positive),
            ("J_m", self.J_m, NonNegative),
            ("b_m", self.b_m, NonNegative),
            ("K_t", self.K_t, Positive),
            ("K_e", self.K_e, Positive),
            ("R_m", self.R_m, Positive),
            ("n", self.n, Positive),
            ("V_max", self.V_max, Positive),
            ("g", self.g, Positive),
        ]
    }

    /// Rejects non-physical values: NaN or infinite anything, zero or negative masses, lengths,
    /// inertias, resistance, gear ratio and constants (rotor inertia and friction may be zero).
    pub fn validate(&self) -> Result<(), ParamError> {
        for (key, value, bound) in self.entries() {
            let reason = if !value.is_finite() {
                Some(format!("must be a finite number, got {value}"))
            } else {
                match bound {
                    Bound::Positive if value <= 0.0 => {
                        Some(format!("must be greater than zero, got {value}"))
                    }
                    Bound::NonNegative if value < 0.0 => {
                        Some(format!("must not be negative, got {value}"))
                    }
                    _ => None,
                }
            };
            if let Some(reason) = reason {
                return Err(ParamError::Invalid { key, reason });
            }
        }
        // The body must actually be an inverted pendulum whose mass matrix is positive definite;
        // with physical values it always is, so failing here means inconsistent inputs.
        let c = self.coefficients();
        if c.e11 * c.e22 - c.e12_0 * c.e12_0 <= 0.0 {
            return Err(ParamError::Invalid {
                key: "I_cg",
                reason: "mass matrix is not positive definite (body inertia too small for M, l_cg, J_m, n)"
                    .into(),
            });
        }
        Ok(())
    }

    /// Lumped coefficients of the equations of motion (docs/model.md, "Nonlinear plant").
    pub fn coefficients(&self) -> Coefficients {
        let n2jm = 2.0 * self.n * self.n * self.J_m;
        Coefficients {
            e11: 2.0 * self.J + (self.M + 2.0 * self.m) * self.r * self.r + n2jm,
            e22: self.I_cg + self.M * self.l_cg * self.l_cg + n2jm,
            mrl: self.M * self.r * self.l_cg,
            n2jm,
            e12_0: self.M * self.r * self.l_cg - n2jm,
            alpha: 2.0 * self.n * self.K_t / self.R_m,
            beta: 2.0 * self.n * self.n * (self.b_m + self.K_t * self.K_e / self.R_m),
            mgl: self.M * self.g * self.l_cg,
        }
    }

    /// Returns these parameters with the upper weight changed to `weight` (see [`UpperWeight`]),
    /// assuming the rest of the body is the reference's.
    pub fn with_upper_weight(&self, weight: UpperWeight) -> Result<Self, ParamError> {
        weight.apply(self)
    }
}

impl fmt::Display for Params {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, (key, value, _)) in self.entries().iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{key}={value}")?;
        }
        Ok(())
    }
}

impl ParamsFile {
    fn resolve(self) -> Result<Params, ParamError> {
        let base = match &self.base {
            Some(name) => Some(Params::named(name)?),
            None => None,
        };
        let pick = |key: &'static str, v: Option<f64>, b: Option<f64>| -> Result<f64, ParamError> {
            v.or(b).ok_or(ParamError::Missing { key })
        };
        let b = base.as_ref();
        let mut p = Params {
            M: pick("M", self.M, b.map(|b| b.M))?,
            l_cg: pick("l_cg", self.l_cg, b.map(|b| b.l_cg))?,
            d: pick("d", self.d, b.map(|b| b.d))?,
            I_cg: pick("I_cg", self.I_cg, b.map(|b| b.I_cg))?,
            m: pick("m", self.m, b.map(|b| b.m))?,
            r: pick("r", self.r, b.map(|b| b.r))?,
            J: pick("J", self.J, b.map(|b| b.J))?,
            J_m: pick("J_m", self.J_m, b.map(|b| b.J_m))?,
            b_m: pick("b_m", self.b_m, b.map(|b| b.b_m))?,
            K_t: pick("K_t", self.K_t, b.map(|b| b.K_t))?,
            K_e: pick("K_e", self.K_e, b.map(|b| b.K_e))?,
            R_m: pick("R_m", self.R_m, b.map(|b| b.R_m))?,
            n: pick("n", self.n, b.map(|b| b.n))?,
            V_max: pick("V_max", self.V_max, b.map(|b| b.V_max))?,
            g: pick("g", self.g, b.map(|b| b.g))?,
        };
        p.validate()?;
        if let Some(kg) = self.upper_weight_kg {
            if self.M.is_some() || self.l_cg.is_some() || self.I_cg.is_some() {
                return Err(ParamError::Invalid {
                    key: "upper_weight_kg",
                    reason: "cannot be combined with explicit M, l_cg or I_cg (it derives them)"
                        .into(),
                });
            }
            p = p.with_upper_weight(UpperWeight {
                mass_kg: kg,
                ..UpperWeight::REFERENCE
            })?;
        }
        Ok(p)
    }
}

/// Lumped coefficients shared by the dynamics and the linearization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// 2J + (M + 2m) r^2 + 2 n^2 J_m
    pub e11: f64,
    /// I_cg + M l^2 + 2 n^2 J_m
    pub e22: f64,
    /// M r l (the part of E12 that scales with cos(theta))
    pub mrl: f64,
    /// 2 n^2 J_m
    pub n2jm: f64,
    /// E12 at theta = 0: M r l - 2 n^2 J_m
    pub e12_0: f64,
    /// Torque per volt, both motors: 2 n K_t / R_m
    pub alpha: f64,
    /// Damping on (phi' - theta'): 2 n^2 (b_m + K_t K_e / R_m)
    pub beta: f64,
    /// M g l
    pub mgl: f64,
}

/// The paper's adjustable upper weight. The body is modelled as a fixed base (motors, batteries,
/// frame) plus a compact weight at `height_m` above the axle; changing the weight moves the
/// combined CG and inertia by the parallel-axis theorem, so M, l_cg and I_cg stay consistent.
///
/// The reference set (M = 25 kg, l_cg = 0.32 m, I_cg = 2.0 kg m^2) contains a 5 kg weight; its
/// height (0.80 m, near the top of the ~1 m frame) is an assumption documented here. The base
/// then is 20 kg with its CG at 0.20 m and 0.56 kg m^2 about its own CG. The weight's own
/// inertia about its centre (`own_inertia_kg_m2`) is ignored by default (a compact lump).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpperWeight {
    pub mass_kg: f64,
    #[serde(default = "UpperWeight::reference_height")]
    pub height_m: f64,
    #[serde(default)]
    pub own_inertia_kg_m2: f64,
}

impl UpperWeight {
    /// The weight contained in [`Params::reference`].
    pub const REFERENCE: UpperWeight = UpperWeight {
        mass_kg: 5.0,
        height_m: 0.80,
        own_inertia_kg_m2: 0.0,
    };

    fn reference_height() -> f64 {
        Self::REFERENCE.height_m
    }

    /// Base body (without the weight) implied by `params` containing the reference weight:
    /// (mass, CG height, inertia about its own CG).
    fn base_of(params: &Params) -> (f64, f64, f64) {
        let w = Self::REFERENCE;
        let mb = params.M - w.mass_kg;
        let lb = (params.M * params.l_cg - w.mass_kg * w.height_m) / mb;
        let ib = params.I_cg
            - mb * (lb - params.l_cg).powi(2)
            - w.mass_kg * (w.height_m - params.l_cg).powi(2)
            - w.own_inertia_kg_m2;
        (mb, lb, ib)
    }

    fn apply(self, params: &Params) -> Result<Params, ParamError> {
        let invalid = |key, reason: &str| ParamError::Invalid {
            key,
            reason: reason.into(),
        };
        if !self.mass_kg.is_finite() || self.mass_kg < 0.0 {
            return Err(invalid(
                "upper_weight_kg",
                "must be a finite, non-negative mass",
            ));
        }
        if !self.height_m.is_finite() || self.height_m <= 0.0 {
            return Err(invalid(
                "upper_weight.height_m",
                "must be a positive height above the axle",
            ));
        }
        if !self.own_inertia_kg_m2.is_finite() || self.own_inertia_kg_m2 < 0.0 {
            return Err(invalid(
                "upper_weight.own_inertia_kg_m2",
                "must not be negative",
            ));
        }
        let (mb, lb, ib) = Self::base_of(params);
        if mb <= 0.0 || ib <= 0.0 {
            return Err(invalid(
                "M",
                "body is too light to contain the reference 5 kg upper weight at 0.80 m",
            ));
        }
        let m_total = mb + self.mass_kg;
        let l = (mb * lb + self.mass_kg * self.height_m) / m_total;
        let i = ib
            + mb * (lb - l).powi(2)
            + self.mass_kg * (self.height_m - l).powi(2)
            + self.own_inertia_kg_m2;
        let out = Params {
            M: m_total,
            l_cg: l,
            I_cg: i,
            ..*params
        };
        out.validate()?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_coefficients_match_the_reference_figures() {
        let c = Params::reference().coefficients();
        assert!((c.alpha - 19.6).abs() < 1e-12);
        assert!((c.beta - 19.4824).abs() < 1e-9, "beta {}", c.beta);
    }

    #[test]
    fn reference_weight_round_trips() {
        let p = Params::reference();
        let same = p.with_upper_weight(UpperWeight::REFERENCE).unwrap();
        assert!((same.M - p.M).abs() < 1e-12);
        assert!((same.l_cg - p.l_cg).abs() < 1e-12);
        assert!((same.I_cg - p.I_cg).abs() < 1e-12);
    }
}
