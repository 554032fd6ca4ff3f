//! The firmware core called directly: frames are handed over as values. The fastest link (CI,
//! sweeps); the DUT runs on the rig's simulated clock, so runs are deterministic.

use super::{Link, LinkError};
use std::collections::VecDeque;
use std::time::Duration;
use wiprig_firmware::reference::DesignedGains;
use wiprig_firmware::session::Session;
use wiprig_protocol::Frame;

pub struct InProcessLink {
    session: Session<DesignedGains>,
    replies: VecDeque<Frame>,
    now_us: u64,
}

impl InProcessLink {
    pub fn new(session: Session<DesignedGains>) -> Self {
        Self {
            session,
            replies: VecDeque::with_capacity(8),
            now_us: 0,
        }
    }
}

impl Link for InProcessLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let replies = &mut self.replies;
        self.session
            .on_frame(frame, self.now_us, &mut |f| replies.push_back(f));
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<Frame>, LinkError> {
        if self.replies.is_empty() {
            let replies = &mut self.replies;
            self.session
                .poll(self.now_us, &mut |f| replies.push_back(f));
        }
        Ok(self.replies.pop_front())
    }

    fn set_time_us(&mut self, now_us: u64) {
        self.now_us = now_us;
    }
}
