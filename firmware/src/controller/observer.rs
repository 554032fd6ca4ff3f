//! The reduced-order disturbance observer in discrete form, as the DSP runs it: one state z and
//! a handful of multiply-adds per sample. The coefficients come from the design tools.
//!
//! Continuous Gopinath form (docs/model.md): z' = -L W z - (L W L + L A) y - L B u,
//! F_hat = z + L y, with y = [phi, phi', theta, theta'] and u the *applied* (saturated) voltage.
//! Discretized exactly for z under a zero-order hold of y and u over one sample:
//! z[k+1] = a_z z[k] + g_y . y[k] + g_u u[k].

/// Which 1x4 gain L (all place the pole at -p; they differ in what the estimate is sensitive to).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "std", serde(rename_all = "kebab-case"))]
pub enum ObserverChoice {
    /// Angular momentum about the wheel contact point: motor constants drop out (default).
    #[default]
    Moment,
    /// Minimum-norm L: least noise.
    MinNorm,
    /// Wheel row only: insensitive to a pitch bias.
    WheelRow,
}

impl ObserverChoice {
    pub const ALL: [ObserverChoice; 3] = [Self::Moment, Self::MinNorm, Self::WheelRow];

    /// The name used in JSON, the CLI and the C header.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Moment => "moment",
            Self::MinNorm => "min-norm",
            Self::WheelRow => "wheel-row",
        }
    }

    /// Index into per-choice tables (the order of [`ObserverChoice::ALL`]).
    pub fn index(self) -> usize {
        match self {
            Self::Moment => 0,
            Self::MinNorm => 1,
            Self::WheelRow => 2,
        }
    }
}

impl core::fmt::Display for ObserverChoice {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The observer as the firmware runs it: only multiply-adds per sample.
///
/// ```text
/// z[k+1]   = a_z z[k] + g_y . y[k] + g_u u[k]
/// F_hat[k] = z[k] + l . y[k]
/// ```
///
/// Built by the design tools (`design::ObserverCoefficients::new`) or, on the DSP, from an
/// [`ObserverBasis`] for any pole and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct ObserverCoefficients {
    pub l: [f64; 4],
    pub a_z: f64,
    pub g_y: [f64; 4],
    pub g_u: f64,
    /// The continuous pole p (rad/s): a_z = exp(-p T).
    pub pole: f64,
    pub choice: ObserverChoice,
    /// Sample period T (s) the coefficients were computed for.
    pub t: f64,
}

impl ObserverCoefficients {
    /// z that makes the estimate `f_hat` for the measurement `y` (start with F_hat = 0).
    pub fn initial_z(&self, y: &[f64; 4], f_hat: f64) -> f64 {
        f_hat - dot(&self.l, y)
    }

    /// `z[k+1]` from `z[k]`, `y[k]` and the applied voltage `u[k]`.
    pub fn step(&self, z: f64, y: &[f64; 4], u: f64) -> f64 {
        self.a_z * z + dot(&self.g_y, y) + self.g_u * u
    }

    /// `F_hat[k] = z[k] + L y[k]`.
    pub fn estimate(&self, z: f64, y: &[f64; 4]) -> f64 {
        z + dot(&self.l, y)
    }
}

/// Observer state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Observer {
    z: f64,
    started: bool,
}

fn dot(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

impl Observer {
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The estimate F_hat for the measurement `y` (call before [`Observer::advance`]).
    pub fn estimate(&mut self, c: &ObserverCoefficients, y: &[f64; 4]) -> f64 {
        if !self.started {
            // Start from F_hat = 0 rather than from z = 0 (which would read as a large push).
            self.started = true;
            self.z = c.initial_z(y, 0.0);
        }
        c.estimate(self.z, y)
    }

    /// Advances z over the sample with `y` measured and `u` applied.
    pub fn advance(&mut self, c: &ObserverCoefficients, y: &[f64; 4], u: f64) {
        self.z = c.step(self.z, y, u);
    }
}

/// The rate-independent part of one observer choice, normalised to a unit pole: L1 with
/// L1 W = 1, and the products L1 A and L1 B. Every choice's L scales linearly with the pole
/// (L = p L1), so the firmware can place the pole anywhere, at any sample rate, without the
/// design tools: that is what lets `Configure` change the observer pole on the DSP.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct ObserverBasis {
    pub choice: ObserverChoice,
    pub l1: [f64; 4],
    pub l1_a: [f64; 4],
    pub l1_b: f64,
}

impl ObserverBasis {
    /// Discrete coefficients for pole `p` (1/s) at sample period `dt` (s).
    ///
    /// With L = p L1 (so L W = p): z' = -p z - (p L + L A) y - L B u, and under a zero-order
    /// hold the scalar z integrates exactly: a_z = exp(-p T), and each input enters with
    /// (1 - a_z) / p times its continuous coefficient, i.e. g_y = -(1 - a_z)(p L1 + L1 A),
    /// g_u = -(1 - a_z) L1 B.
    pub fn coefficients(&self, pole: f64, dt: f64) -> ObserverCoefficients {
        let a_z = libm::exp(-pole * dt);
        // 1 - exp(-p T) without cancellation for small p T.
        let k = -libm::expm1(-pole * dt);
        let mut l = [0.0; 4];
        let mut g_y = [0.0; 4];
        for i in 0..4 {
            l[i] = pole * self.l1[i];
            g_y[i] = -k * (pole * self.l1[i] + self.l1_a[i]);
        }
        ObserverCoefficients {
            choice: self.choice,
            pole,
            l,
            a_z,
            g_y,
            g_u: -k * self.l1_b,
            t: dt,
        }
    }
}
