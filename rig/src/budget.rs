//! The rig's own timing budget in a real-time run, and the stalls it measures against it.
//!
//! A real-time run judges the DUT only if the rig itself kept time. When the rig's loop stalls
//! (the host preempted it, the hypervisor took the vCPU), the DUT's last command is held for
//! the whole stall while the plant keeps moving: the controller did not get to act. A long
//! enough stall tips the robot over whatever the firmware does, and a verdict blaming the
//! controller for that is a lie. So every real-time run carries a budget, and a run whose rig
//! broke it is `invalid`: its metrics are kept and shown, but it is neither a pass nor a fail.
//!
//! **Why these defaults.** They come from the plant, not from any machine:
//!
//! - *Stall.* Held open loop for `T` seconds, the robot's tilt mode grows like
//!   `exp(lambda T)`, `lambda` the unstable open-loop pole (+3.32 1/s for the reference set,
//!   more with a heavier top). A stall may let that mode grow by at most
//!   [`MAX_TILT_MODE_GROWTH`] (7 %), a disturbance the closed loop rejects like a slight push,
//!   far from the margin the paper's tilt bound leaves; so
//!   `max_stall = ln(1.07) / lambda`, 20.4 ms for the reference set. The isolated 10-12 ms
//!   stalls of a quiet, shared VM pass; a 100 ms stall (a 39 % growth) does not.
//! - *Overruns.* A period whose work starts a whole period late (or is skipped by a stall)
//!   leaves the fastest closed-loop mode (-104.7 1/s, time constant 9.6 ms) unsampled for that
//!   period; at 1 kHz it is sampled about ten times per time constant. At most
//!   [`DEFAULT_MAX_OVERRUN_RATE`] (1 %) of the periods may be lost, so it is still sampled
//!   nine-and-a-half times per time constant on average.

use serde::{Deserialize, Serialize};

/// The largest growth of the unstable tilt mode one stall may cause (a factor of 1.07).
pub const MAX_TILT_MODE_GROWTH: f64 = 0.07;
/// The share of periods that may overrun (or be skipped by stalls) by default.
pub const DEFAULT_MAX_OVERRUN_RATE: f64 = 0.01;
/// The stalls kept with a run, worst first (a run records how many more there were): bounded,
/// because a host that stalls every period must not grow a run's record without bound.
pub const MAX_STALLS_KEPT: usize = 256;

/// What the rig does when it breaks its budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnBudget {
    /// Run to the end; the verdict is `invalid` (the default).
    #[default]
    Invalidate,
    /// Stop the run at once, keeping its data; the verdict is `invalid`.
    Abort,
    /// Run to the end and judge the DUT anyway (the breach is still recorded).
    Continue,
}

/// The default stall budget for a plant whose unstable open-loop pole is `lambda` (1/s): the
/// stall that grows the tilt mode by [`MAX_TILT_MODE_GROWTH`]. A plant with no unstable pole
/// (`lambda <= 0`) is not hurt by a held command: the budget is then one second.
pub fn default_max_stall_s(lambda: f64) -> f64 {
    if lambda > 0.0 {
        (1.0 + MAX_TILT_MODE_GROWTH).ln() / lambda
    } else {
        1.0
    }
}

/// The unstable open-loop pole of the plant with `params` (1/s; 0 when it has none): the rate
/// at which a held command lets the tilt run away.
pub fn unstable_pole(params: &wiprig_plant_emulator::Params) -> f64 {
    wiprig_plant_emulator::linearize::Linearization::analytic(params)
        .open_loop_poles()
        .and_then(|poles| poles.iter().map(|p| p.re).reduce(f64::max))
        .unwrap_or(0.0)
        .max(0.0)
}

/// The budget a run is held to, resolved from its spec and its plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingBudget {
    pub max_stall_ms: f64,
    pub max_overrun_rate: f64,
    pub on_budget: OnBudget,
    /// The unstable pole the stall default came from (1/s).
    pub unstable_pole: f64,
}

impl TimingBudget {
    /// The spec's values where it sets them, else the defaults for a plant whose unstable pole
    /// is `unstable_pole`.
    pub fn resolve(
        max_stall_ms: Option<f64>,
        max_overrun_rate: Option<f64>,
        on_budget: OnBudget,
        unstable_pole: f64,
    ) -> Self {
        Self {
            max_stall_ms: max_stall_ms.unwrap_or_else(|| default_max_stall_s(unstable_pole) * 1e3),
            max_overrun_rate: max_overrun_rate.unwrap_or(DEFAULT_MAX_OVERRUN_RATE),
            on_budget,
            unstable_pole,
        }
    }
}

/// One stall of the rig's loop: it woke `late_ms` after the deadline of the period at `at_s`
/// (rig time), and `missed` whole periods went by without a sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stall {
    pub at_s: f64,
    pub late_ms: f64,
    pub missed: u64,
}

/// How the rig broke its budget: the reason a run is `invalid`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Breach {
    Stall {
        at_s: f64,
        late_ms: f64,
        budget_ms: f64,
    },
    OverrunRate {
        overruns: u64,
        periods: u64,
        budget: f64,
    },
}

/// A lateness for people: ms to a tenth, below a millisecond in us.
fn duration_words(ms: f64) -> String {
    if ms >= 1.0 {
        format!("{ms:.1} ms")
    } else if ms >= 0.001 {
        format!("{:.0} us", ms * 1e3)
    } else {
        format!("{:.0} ns", ms * 1e6)
    }
}

impl std::fmt::Display for Breach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Breach::Stall {
                at_s,
                late_ms,
                budget_ms,
            } => write!(
                f,
                "the rig's loop woke {} late at t = {at_s:.2} s (budget {})",
                duration_words(*late_ms),
                duration_words(*budget_ms)
            ),
            Breach::OverrunRate {
                overruns,
                periods,
                budget,
            } => write!(
                f,
                "the rig's loop overran {overruns} of {periods} periods ({:.2} %, budget {:.2} %)",
                100.0 * *overruns as f64 / (*periods).max(1) as f64,
                100.0 * budget
            ),
        }
    }
}

/// The rig's timing as a run goes: stalls, overruns, and the first breach of the budget.
#[derive(Debug, Clone)]
pub struct BudgetWatch {
    pub budget: TimingBudget,
    /// The planned number of periods (the overrun rate is over the whole run).
    planned: u64,
    overruns: u64,
    stalls: Vec<Stall>,
    stalls_total: u64,
    breach: Option<Breach>,
}

/// What a run records of its rig's timing against the budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BudgetReport {
    pub budget: TimingBudget,
    /// The worst stalls, in time order (at most [`MAX_STALLS_KEPT`]).
    pub stalls: Vec<Stall>,
    /// Every stall, also those not kept.
    pub stalls_total: u64,
    /// The first breach, when the rig broke its budget.
    pub breach: Option<Breach>,
}

impl BudgetWatch {
    pub fn new(budget: TimingBudget, planned_periods: u64) -> Self {
        Self {
            budget,
            planned: planned_periods.max(1),
            overruns: 0,
            stalls: Vec::new(),
            stalls_total: 0,
            breach: None,
        }
    }

    /// Books one wake of the loop, `late_s` after the deadline of the period at `at_s`, with
    /// `missed` whole periods gone by (0 for an ordinary wake); whether the budget is broken
    /// now (it stays broken).
    pub fn woke(&mut self, at_s: f64, late_s: f64, missed: u64) -> bool {
        if missed > 0 {
            self.overruns += missed;
            self.stalls_total += 1;
            let stall = Stall {
                at_s,
                late_ms: late_s * 1e3,
                missed,
            };
            if self.stalls.len() < MAX_STALLS_KEPT {
                self.stalls.push(stall);
            } else if let Some((i, least)) = self
                .stalls
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.late_ms.total_cmp(&b.1.late_ms))
                && least.late_ms < stall.late_ms
            {
                // Keep the worst: drop the mildest, keep time order.
                self.stalls.remove(i);
                self.stalls.push(stall);
            }
        }
        if self.breach.is_none() {
            let late_ms = late_s * 1e3;
            if late_ms > self.budget.max_stall_ms {
                self.breach = Some(Breach::Stall {
                    at_s,
                    late_ms,
                    budget_ms: self.budget.max_stall_ms,
                });
            } else if self.overruns as f64 > self.budget.max_overrun_rate * self.planned as f64 {
                // Past this many, the whole run's rate is over budget whatever follows.
                self.breach = Some(Breach::OverrunRate {
                    overruns: self.overruns,
                    periods: self.planned,
                    budget: self.budget.max_overrun_rate,
                });
            }
        }
        self.breach.is_some()
    }

    /// Whether the run must stop now.
    pub fn must_abort(&self) -> bool {
        self.breach.is_some() && self.budget.on_budget == OnBudget::Abort
    }

    /// The breach, as words (empty when there is none).
    pub fn report_breach(&self) -> String {
        self.breach
            .as_ref()
            .map(ToString::to_string)
            .unwrap_or_default()
    }

    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    pub fn report(self) -> BudgetReport {
        BudgetReport {
            budget: self.budget,
            stalls: self.stalls,
            stalls_total: self.stalls_total,
            breach: self.breach,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget(on_budget: OnBudget) -> TimingBudget {
        TimingBudget {
            max_stall_ms: default_max_stall_s(3.318) * 1e3,
            max_overrun_rate: DEFAULT_MAX_OVERRUN_RATE,
            on_budget,
            unstable_pole: 3.318,
        }
    }

    #[test]
    fn the_default_stall_budget_is_the_stall_that_grows_the_tilt_mode_by_seven_percent() {
        let t = default_max_stall_s(3.318);
        assert!((t - 0.020_39).abs() < 1e-4, "{t}");
        // The closed form: the mode grows by exactly the allowed factor over the budget.
        assert!(((3.318 * t).exp() - 1.07).abs() < 1e-12);
        // A quiet VM's 12 ms stall is inside, a 100 ms one far outside (39 % growth).
        assert!(0.012 < t && t < 0.100);
        assert!((3.318f64 * 0.1).exp() > 1.39);
        // A heavier top (faster pole) gets a shorter budget.
        assert!(default_max_stall_s(4.0) < t);
    }

    #[test]
    fn the_reference_plant_gives_the_documented_budget() {
        let params = wiprig_plant_emulator::Params::reference();
        let pole = unstable_pole(&params);
        assert!((pole - 3.318).abs() < 1e-3, "{pole}");
        let b = TimingBudget::resolve(None, None, OnBudget::Invalidate, pole);
        assert!((b.max_stall_ms - 20.4).abs() < 0.05, "{}", b.max_stall_ms);
        assert_eq!(b.max_overrun_rate, DEFAULT_MAX_OVERRUN_RATE);
        let set = TimingBudget::resolve(Some(5.0), Some(0.5), OnBudget::Abort, pole);
        assert_eq!((set.max_stall_ms, set.max_overrun_rate), (5.0, 0.5));
    }

    #[test]
    fn a_stall_over_budget_is_a_breach_that_names_its_time_and_length() {
        let mut w = BudgetWatch::new(budget(OnBudget::Invalidate), 10_000);
        assert!(!w.woke(1.0, 0.012, 11));
        assert!(w.woke(8.41, 0.0998, 99));
        assert!(!w.must_abort());
        let r = w.report();
        assert_eq!(r.stalls_total, 2);
        let reason = r.breach.unwrap().to_string();
        assert_eq!(
            reason,
            "the rig's loop woke 99.8 ms late at t = 8.41 s (budget 20.4 ms)"
        );
    }

    #[test]
    fn overruns_past_the_rate_of_the_whole_run_are_a_breach_and_abort_stops() {
        let mut w = BudgetWatch::new(budget(OnBudget::Abort), 1000);
        for k in 0..10 {
            assert!(!w.woke(f64::from(k), 0.0015, 1), "{k}");
        }
        assert!(w.woke(11.0, 0.0015, 1));
        assert!(w.must_abort());
        assert!(
            w.report()
                .breach
                .unwrap()
                .to_string()
                .contains("11 of 1000")
        );
    }

    #[test]
    fn the_worst_stalls_are_kept_in_time_order_and_all_are_counted() {
        let mut w = BudgetWatch::new(
            TimingBudget {
                max_overrun_rate: 1.0,
                ..budget(OnBudget::Continue)
            },
            1_000_000,
        );
        for k in 0..(MAX_STALLS_KEPT as u64 * 3) {
            let late = if k == 700 { 0.015 } else { 0.002 };
            w.woke(k as f64, late, 1);
        }
        let r = w.report();
        assert_eq!(r.stalls.len(), MAX_STALLS_KEPT);
        assert_eq!(r.stalls_total, MAX_STALLS_KEPT as u64 * 3);
        assert!(r.stalls.iter().any(|s| s.at_s == 700.0));
        assert!(r.stalls.windows(2).all(|p| p[0].at_s <= p[1].at_s));
    }
}
