//! In-process, but every frame crosses the protocol codec both ways: encoded to bytes, decoded
//! by the DUT's own streaming decoder, replies encoded and decoded by the rig's. The CI default:
//! it exercises the contract at in-process speed and stays deterministic.

use super::{LineNoise, Link, LinkError};
use std::collections::VecDeque;
use std::time::Duration;
use wiprig_firmware::reference::DesignedGains;
use wiprig_firmware::session::Session;
use wiprig_protocol::{Decoder, DecoderStats, Frame, MAX_FRAME_LEN, encode_frame};

pub struct WireLink {
    session: Session<DesignedGains>,
    dut_decoder: Decoder,
    rig_decoder: Decoder,
    replies: VecDeque<Frame>,
    now_us: u64,
    noise: LineNoise,
}

impl WireLink {
    pub fn new(session: Session<DesignedGains>) -> Self {
        Self {
            session,
            dut_decoder: Decoder::new(),
            rig_decoder: Decoder::new(),
            replies: VecDeque::with_capacity(8),
            now_us: 0,
            noise: LineNoise::default(),
        }
    }

    /// Encodes the DUT's reply and feeds it through the rig's decoder.
    fn deliver(
        rig_decoder: &mut Decoder,
        replies: &mut VecDeque<Frame>,
        noise: &mut LineNoise,
        reply: Frame,
    ) {
        let mut wire = [0u8; MAX_FRAME_LEN];
        if let Ok(n) = encode_frame(&reply, &mut wire) {
            noise.apply(&mut wire[..n]);
            rig_decoder.push(&wire[..n], |f| replies.push_back(f));
        }
    }
}

impl Link for WireLink {
    fn send(&mut self, frame: &Frame) -> Result<(), LinkError> {
        let mut wire = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(frame, &mut wire)
            .map_err(|e| LinkError::Lost(format!("cannot encode a rig frame: {e}")))?;
        self.noise.apply(&mut wire[..n]);
        let (session, now, rig, replies, noise) = (
            &mut self.session,
            self.now_us,
            &mut self.rig_decoder,
            &mut self.replies,
            &mut self.noise,
        );
        self.dut_decoder.push(&wire[..n], |decoded| {
            session.on_frame(&decoded, now, &mut |reply| {
                Self::deliver(rig, replies, noise, reply)
            });
        });
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<Frame>, LinkError> {
        if self.replies.is_empty() {
            let (rig, replies, noise) = (&mut self.rig_decoder, &mut self.replies, &mut self.noise);
            self.session.poll(self.now_us, &mut |reply| {
                Self::deliver(rig, replies, noise, reply)
            });
        }
        Ok(self.replies.pop_front())
    }

    fn set_time_us(&mut self, now_us: u64) {
        self.now_us = now_us;
    }

    fn set_corruption(&mut self, p: f64) {
        self.noise.p = p;
    }

    fn decoder_stats(&self) -> DecoderStats {
        *self.rig_decoder.stats()
    }
}
