//! The power loss fault: the DUT is off for the window. Its hook only says so; what that means
//! (no frame either way, the motor bridge unpowered) is the loops' business, since only they
//! decide what is sent and what the plant gets.

use super::FaultHook;

/// Nothing to configure and nothing to refuse: a window is all a power loss has.
pub(super) struct PowerLoss;

impl FaultHook for PowerLoss {
    fn cuts_power(&self) -> bool {
        true
    }
}
