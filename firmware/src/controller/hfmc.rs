//! Human-friendly motion control (paper eq. 7-8): the estimated push, past a dead zone, is
//! integrated into a wheel-angle reference so the robot yields instead of resisting.

/// HFMC settings. With F_d positive toward -x, `h` must be negative for the robot to move
/// with the push (docs/model.md).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct HfmcConfig {
    pub enabled: bool,
    /// phi_ref = h * integral(deadzone(F_hat)) dt, rad per N s.
    pub h: f64,
    /// Below this |F_hat| (N) nothing moves: estimation noise and model error must not walk
    /// the robot away.
    pub dead_zone_lower_n: f64,
    /// Above this |F_hat| (N) the estimate passes in full; between the two it ramps linearly so
    /// the reference rate has no jump.
    pub dead_zone_upper_n: f64,
}

impl Default for HfmcConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            h: -0.4,
            dead_zone_lower_n: 5.0,
            dead_zone_upper_n: 15.0,
        }
    }
}

/// The soft dead zone: 0 below `lower`, identity above `upper`, a continuous ramp between.
pub fn dead_zone(f: f64, lower: f64, upper: f64) -> f64 {
    let a = libm::fabs(f);
    if a <= lower {
        0.0
    } else if a >= upper || upper <= lower {
        f
    } else {
        libm::copysign(upper * (a - lower) / (upper - lower), f)
    }
}

/// The reference integrator.
#[derive(Debug, Clone, Copy, Default)]
pub struct Hfmc {
    phi_ref: f64,
}

impl Hfmc {
    pub fn reset(&mut self) {
        self.phi_ref = 0.0;
    }

    pub fn phi_ref(&self) -> f64 {
        self.phi_ref
    }

    /// Whether the estimate is past the dead zone (the reference is moving).
    pub fn active(cfg: &HfmcConfig, f_hat: f64) -> bool {
        cfg.enabled && libm::fabs(f_hat) > cfg.dead_zone_lower_n
    }

    /// Integrates the estimate over one sample and returns the reference to use now.
    pub fn update(&mut self, cfg: &HfmcConfig, f_hat: f64, dt: f64) -> f64 {
        if cfg.enabled {
            self.phi_ref +=
                cfg.h * dead_zone(f_hat, cfg.dead_zone_lower_n, cfg.dead_zone_upper_n) * dt;
        }
        self.phi_ref
    }
}
