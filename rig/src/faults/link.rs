//! The link fault: the line between rig and DUT damages octets, loses sensor frames, or delays
//! replies. Its hook only states the effect; the injector combines the effects of every active
//! link fault (the drop decision and the delay line draw from the shared stream, once per
//! sample, whatever the number of link faults), and the link itself flips the bits (its line
//! noise, in `link/noise.rs`, set through `Link::set_corruption`), because only a link that
//! carries octets has any to flip.

use super::check::probability;
use super::{FaultHook, MAX_DELAY_PERIODS};
use crate::link::LinkCapabilities;

/// What a fault does to the link while active. The injector combines the active faults'
/// effects by taking the largest of each (two lossy stretches of cable are not modelled as
/// adding up), so [`LinkEffect::NONE`] is the neutral element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkEffect {
    /// Each octet (both directions) gets one random bit flipped with this probability.
    pub corrupt_byte_probability: f64,
    /// Each sensor frame the rig would send is dropped with this probability.
    pub drop_frame_probability: f64,
    /// The rig applies each reply this many periods after it arrived.
    pub delay_periods: u32,
    /// Plus a random 0..=jitter_periods more, per reply.
    pub jitter_periods: u32,
}

impl LinkEffect {
    pub const NONE: LinkEffect = LinkEffect {
        corrupt_byte_probability: 0.0,
        drop_frame_probability: 0.0,
        delay_periods: 0,
        jitter_periods: 0,
    };

    /// The worse of two effects, field by field.
    pub(super) fn max(self, other: LinkEffect) -> LinkEffect {
        LinkEffect {
            corrupt_byte_probability: self
                .corrupt_byte_probability
                .max(other.corrupt_byte_probability),
            drop_frame_probability: self
                .drop_frame_probability
                .max(other.drop_frame_probability),
            delay_periods: self.delay_periods.max(other.delay_periods),
            jitter_periods: self.jitter_periods.max(other.jitter_periods),
        }
    }
}

/// A link fault is its effect and nothing else: it keeps no state of its own.
pub(super) struct LinkFault(pub(super) LinkEffect);

impl FaultHook for LinkFault {
    fn validate(&self, link: &LinkCapabilities) -> Result<(), String> {
        let e = &self.0;
        probability("corrupt_byte_probability", e.corrupt_byte_probability)?;
        probability("drop_frame_probability", e.drop_frame_probability)?;
        if e.delay_periods as usize + e.jitter_periods as usize > MAX_DELAY_PERIODS {
            return Err(format!(
                "delay_periods + jitter_periods must be <= {MAX_DELAY_PERIODS}"
            ));
        }
        // Refused rather than silently ignored: a run that asked for bit errors and got none
        // would pass for a robust DUT.
        if e.corrupt_byte_probability > 0.0 && !link.carries_bytes {
            return Err("byte corruption needs a link that carries bytes (wire, pty, serial); in-process passes frames as values".into());
        }
        Ok(())
    }

    fn link_effect(&self) -> LinkEffect {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::LinkKind;

    fn corrupting(p: f64) -> LinkFault {
        LinkFault(LinkEffect {
            corrupt_byte_probability: p,
            ..LinkEffect::NONE
        })
    }

    #[test]
    fn byte_corruption_needs_a_link_that_carries_bytes() {
        let e = corrupting(0.1)
            .validate(LinkKind::InProcess.capabilities())
            .unwrap_err();
        assert!(
            e.starts_with("byte corruption needs a link that carries bytes"),
            "{e}"
        );
        corrupting(0.1)
            .validate(LinkKind::Wire.capabilities())
            .unwrap();
        // Drops and delays are the rig's own doing: any link takes them.
        let late = LinkFault(LinkEffect {
            drop_frame_probability: 0.5,
            delay_periods: 3,
            ..LinkEffect::NONE
        });
        late.validate(LinkKind::InProcess.capabilities()).unwrap();
    }

    #[test]
    fn the_delay_line_bounds_delay_plus_jitter() {
        let long = |delay_periods, jitter_periods| {
            LinkFault(LinkEffect {
                delay_periods,
                jitter_periods,
                ..LinkEffect::NONE
            })
            .validate(LinkKind::Wire.capabilities())
        };
        long(999, 1).unwrap();
        assert_eq!(
            long(999, 2).unwrap_err(),
            format!("delay_periods + jitter_periods must be <= {MAX_DELAY_PERIODS}")
        );
        // No overflow on the sum.
        long(u32::MAX, u32::MAX).unwrap_err();
    }

    #[test]
    fn effects_combine_by_the_worst_of_each() {
        let a = LinkEffect {
            corrupt_byte_probability: 0.2,
            drop_frame_probability: 0.0,
            delay_periods: 1,
            jitter_periods: 4,
        };
        let b = LinkEffect {
            corrupt_byte_probability: 0.1,
            drop_frame_probability: 0.3,
            delay_periods: 5,
            jitter_periods: 0,
        };
        let worst = LinkEffect {
            corrupt_byte_probability: 0.2,
            drop_frame_probability: 0.3,
            delay_periods: 5,
            jitter_periods: 4,
        };
        assert_eq!(a.max(b), worst);
        assert_eq!(a.max(LinkEffect::NONE), a);
    }
}
