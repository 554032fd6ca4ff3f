//! The delay line of the link faults: replies applied some periods after they arrived. It sits
//! in the injector rather than in the link fault's hook because one line serves every link
//! fault at once (their delays combined), and because it must keep running, emptying itself,
//! after the last delay fault's window has closed.

use super::MAX_DELAY_PERIODS;
use std::collections::VecDeque;
use wiprig_plant_emulator::rng::NoiseRng;
use wiprig_protocol::ActuatorFrame;

#[derive(Default)]
pub(super) struct DelayLine {
    /// Replies waiting to be applied: (due sample index, reply).
    delayed: VecDeque<(u64, ActuatorFrame)>,
    /// The reply currently applied.
    current: Option<ActuatorFrame>,
    /// Index of the sample this call applies.
    sample: u64,
}

impl DelayLine {
    /// The reply to apply now, given the newest one received, under a delay of `delay` periods
    /// plus a random 0..=`jitter`. Draws one uniform from `rng` when `jitter > 0`, none
    /// otherwise. Once per applied sample.
    pub(super) fn apply(
        &mut self,
        delay: u32,
        jitter: u32,
        newest: ActuatorFrame,
        rng: &mut NoiseRng,
    ) -> ActuatorFrame {
        let k = self.sample;
        self.sample += 1;
        if delay == 0 && jitter == 0 && self.delayed.is_empty() {
            self.current = Some(newest);
            return newest;
        }
        let extra = if jitter > 0 {
            ((rng.uniform() * f64::from(jitter + 1)) as u64).min(u64::from(jitter))
        } else {
            0
        };
        // Keep arrival order: a reply never overtakes an older one on a serial line.
        let due = k + u64::from(delay) + extra;
        let due = self.delayed.back().map_or(due, |&(d, _)| due.max(d));
        if self.delayed.len() <= MAX_DELAY_PERIODS {
            self.delayed.push_back((due, newest));
        }
        while let Some(&(d, f)) = self.delayed.front() {
            if d > k {
                break;
            }
            self.current = Some(f);
            self.delayed.pop_front();
        }
        self.current.unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reply told apart by its command (0 is the default frame: nothing applied yet).
    fn reply(n: i16) -> ActuatorFrame {
        ActuatorFrame {
            motor_left_mv: n,
            ..ActuatorFrame::default()
        }
    }

    #[test]
    fn a_fixed_delay_applies_each_reply_that_many_periods_later_then_drains_in_order() {
        let mut line = DelayLine::default();
        let mut rng = NoiseRng::new(1, 0);
        let got: Vec<i16> = (1..=6)
            .map(|i| line.apply(2, 0, reply(i), &mut rng).motor_left_mv)
            .collect();
        // Nothing received yet is due for the first two periods: the default (no) reply.
        assert_eq!(got, [0, 0, 1, 2, 3, 4]);
        // The window closed: what the line holds still comes out in arrival order (the
        // newest reply queued behind it, not overtaking), then replies pass straight through.
        let after: Vec<i16> = (7..=9)
            .map(|i| line.apply(0, 0, reply(i), &mut rng).motor_left_mv)
            .collect();
        assert_eq!(after, [5, 8, 9]);
    }

    #[test]
    fn jitter_never_reorders_replies() {
        let mut line = DelayLine::default();
        let mut rng = NoiseRng::new(7, 0);
        let mut last = 0;
        for i in 1..=500 {
            let got = line.apply(1, 5, reply(i), &mut rng).motor_left_mv;
            assert!(got >= last, "reply {got} after {last}");
            last = got;
        }
    }
}
