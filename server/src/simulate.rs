//! Open-loop truth trajectories for model validation (`wiprig simulate`): drive the nonlinear
//! plant with a logged or constant voltage and a disturbance script, record the true state.
//! Pure: the caller reads files and writes output.

use serde::Serialize;
use wiprig_plant_emulator::Input;
use wiprig_plant_emulator::dynamics::{Plant, PlantState, Push};

/// Why a simulation request was refused (names the option at fault).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulateError {
    #[error("{field}: {reason}")]
    Invalid { field: &'static str, reason: String },
    #[error("voltage CSV line {line}: {reason}")]
    VoltageCsv { line: usize, reason: String },
    #[error("plant: {0}")]
    Plant(#[from] wiprig_plant_emulator::dynamics::PlantError),
}

/// The motor voltage over time (same on both motors).
#[derive(Debug, Clone, PartialEq)]
pub enum VoltageSource {
    Constant(f64),
    /// Samples `(t_s, volts)`, strictly increasing in time, held from each sample to the next
    /// (zero-order hold, as a DAC or PWM stage does); before the first sample 0 V.
    Profile(Vec<(f64, f64)>),
}

impl VoltageSource {
    /// Parses `t_s,voltage_v` lines; a header line and `#` comments are allowed.
    pub fn from_csv(text: &str) -> Result<Self, SimulateError> {
        let mut points: Vec<(f64, f64)> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let content = raw.split('#').next().unwrap_or("").trim();
            if content.is_empty() {
                continue;
            }
            let mut cols = content.split(',').map(str::trim);
            let (Some(a), Some(b), None) = (cols.next(), cols.next(), cols.next()) else {
                return Err(SimulateError::VoltageCsv {
                    line,
                    reason: format!("expected two columns `t_s,voltage_v`, got `{content}`"),
                });
            };
            let (t, v) = match (a.parse::<f64>(), b.parse::<f64>()) {
                (Ok(t), Ok(v)) => (t, v),
                // The first non-comment line may be a header.
                _ if points.is_empty() && a.parse::<f64>().is_err() => continue,
                _ => {
                    return Err(SimulateError::VoltageCsv {
                        line,
                        reason: format!("not two numbers: `{content}`"),
                    });
                }
            };
            if !(t.is_finite() && v.is_finite()) {
                return Err(SimulateError::VoltageCsv {
                    line,
                    reason: "non-finite value".into(),
                });
            }
            if let Some(&(prev, _)) = points.last()
                && t <= prev
            {
                return Err(SimulateError::VoltageCsv {
                    line,
                    reason: format!("time {t} s is not after the previous sample ({prev} s)"),
                });
            }
            points.push((t, v));
        }
        if points.is_empty() {
            return Err(SimulateError::VoltageCsv {
                line: 0,
                reason: "no samples".into(),
            });
        }
        Ok(VoltageSource::Profile(points))
    }

    /// Voltage at time `t`; `cursor` makes the sequential lookup O(1) amortized.
    fn at(&self, t: f64, cursor: &mut usize) -> f64 {
        match self {
            VoltageSource::Constant(v) => *v,
            VoltageSource::Profile(points) => {
                while *cursor + 1 < points.len() && points[*cursor + 1].0 <= t {
                    *cursor += 1;
                }
                match points.get(*cursor) {
                    Some(&(t0, v)) if t0 <= t => v,
                    _ => 0.0,
                }
            }
        }
    }
}

/// One simulation request.
#[derive(Debug, Clone)]
pub struct Request {
    pub x0: [f64; 4],
    pub voltage: VoltageSource,
    pub duration_s: f64,
    pub dt_s: f64,
}

/// Columns of the truth trajectory; row k is the state at `t[k]` (row 0 is the initial state).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub phi: Vec<f64>,
    pub phi_dot: Vec<f64>,
    pub theta: Vec<f64>,
    pub theta_dot: Vec<f64>,
    /// The disturbance force F_d (N, positive toward -x) applied over the step that follows.
    pub fd: Vec<f64>,
    /// The voltage applied (after saturation) over the step that follows.
    pub voltage: Vec<f64>,
    /// Time at which the body touched the floor, if it did.
    pub fell_at_s: Option<f64>,
}

impl Trajectory {
    /// CSV with a header row, one sample per line.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("t,phi,phi_dot,theta,theta_dot,fd,voltage\n");
        for k in 0..self.t.len() {
            out.push_str(&format!(
                "{},{},{},{},{},{},{}\n",
                self.t[k],
                self.phi[k],
                self.phi_dot[k],
                self.theta[k],
                self.theta_dot[k],
                self.fd[k],
                self.voltage[k]
            ));
        }
        out
    }

    fn record(&mut self, s: &PlantState, fd: f64, v: f64) {
        self.t.push(s.t);
        self.phi.push(s.phi);
        self.phi_dot.push(s.phi_dot);
        self.theta.push(s.theta);
        self.theta_dot.push(s.theta_dot);
        self.fd.push(fd);
        self.voltage.push(v);
    }
}

/// Runs the open-loop simulation. `push_at(t)` gives the disturbance acting at time `t`.
pub fn simulate(
    plant: &Plant,
    req: &Request,
    push_at: impl Fn(f64) -> Push,
) -> Result<Trajectory, SimulateError> {
    let invalid = |field, reason: String| SimulateError::Invalid { field, reason };
    if !(req.dt_s.is_finite() && req.dt_s > 0.0) {
        return Err(invalid("dt", format!("must be > 0 s, got {}", req.dt_s)));
    }
    if !(req.duration_s.is_finite() && req.duration_s > 0.0) {
        return Err(invalid(
            "duration",
            format!("must be > 0 s, got {}", req.duration_s),
        ));
    }
    let steps = (req.duration_s / req.dt_s).round();
    if steps > 50_000_000.0 {
        return Err(invalid(
            "dt",
            format!("{steps} steps is more than the 5e7 allowed"),
        ));
    }
    if let Some(bad) = req.x0.iter().find(|v| !v.is_finite()) {
        return Err(invalid("x0", format!("must be finite, got {bad}")));
    }
    let steps = steps as usize;
    let [phi, phi_dot, theta, theta_dot] = req.x0;
    let mut s = PlantState {
        phi,
        phi_dot,
        theta,
        theta_dot,
        ..Default::default()
    };
    let mut out = Trajectory::default();
    let mut cursor = 0;
    let vmax = plant.params().V_max;
    for k in 0..=steps {
        // Time from the step index, not accumulated, so long runs do not drift.
        let t = k as f64 * req.dt_s;
        let push = push_at(t);
        let v = req.voltage.at(t, &mut cursor);
        out.record(&s, push.force_n, v.clamp(-vmax, vmax));
        if k == steps {
            break;
        }
        plant.step(
            &mut s,
            req.dt_s,
            &Input {
                push,
                ..Input::voltage(v)
            },
        )?;
        s.t = (k + 1) as f64 * req.dt_s;
    }
    out.fell_at_s = s.fell_at_s;
    Ok(out)
}
