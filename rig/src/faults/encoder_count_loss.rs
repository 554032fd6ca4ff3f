//! The encoder count loss fault: the quadrature decoder misses a fraction of one encoder's
//! counts. Missed counts are gone for good, so this hook, unlike the others, acts outside its
//! window too: it tracks the true count every sample (so that the window's first step is
//! measured from the sample before it, not from the run's start) and keeps subtracting what
//! it lost once the window has closed.

use super::check::probability;
use super::{FaultHook, SensorChannel};
use crate::link::LinkCapabilities;
use wiprig_plant_emulator::rng::NoiseRng;
use wiprig_protocol::SensorFrame;

pub(super) struct EncoderCountLoss {
    channel: SensorChannel,
    fraction: f64,
    /// The last true count seen (any sample, active or not).
    last: Option<f64>,
    /// Counts lost so far (fractional: a whole count goes once enough steps have lost parts).
    lost: f64,
}

impl EncoderCountLoss {
    pub(super) fn new(channel: SensorChannel, fraction: f64) -> Self {
        Self {
            channel,
            fraction,
            last: None,
            lost: 0.0,
        }
    }
}

impl FaultHook for EncoderCountLoss {
    fn validate(&self, _link: &LinkCapabilities) -> Result<(), String> {
        let channel = self.channel;
        if !channel.is_encoder() {
            return Err(format!(
                "encoder_count_loss needs an encoder channel, got {channel:?}"
            ));
        }
        probability("fraction", self.fraction)
    }

    /// Draws nothing: the loss is a fraction of the motion, not a random miss.
    fn on_sensors(
        &mut self,
        active: bool,
        _t: f64,
        _from_s: f64,
        frame: &mut SensorFrame,
        _rng: &mut NoiseRng,
    ) {
        let clean = self.channel.read(frame);
        if let Some(prev) = self.last
            && active
        {
            self.lost += self.fraction * (clean - prev);
        }
        self.last = Some(clean);
        self.channel.write(frame, clean - self.lost.trunc());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn left(count: i32) -> SensorFrame {
        SensorFrame {
            encoder_left: count,
            ..SensorFrame::default()
        }
    }

    #[test]
    fn lost_counts_leave_an_offset_that_stays_after_the_window() {
        let mut f = EncoderCountLoss::new(SensorChannel::EncoderLeft, 0.5);
        let mut rng = NoiseRng::new(1, 0);
        let mut seen = Vec::new();
        // (true count, window active): moves 100 before, 100 inside, 100 after the window.
        for (count, active) in [
            (0, false),
            (100, false),
            (200, true),
            (300, false),
            (400, false),
        ] {
            let mut frame = left(count);
            f.on_sensors(active, 0.0, 0.0, &mut frame, &mut rng);
            seen.push(frame.encoder_left);
        }
        // Half of the step inside the window is lost (measured from the sample before it),
        // and the 50 counts stay lost; motion after the window is counted in full.
        assert_eq!(seen, [0, 100, 150, 250, 350]);
    }

    #[test]
    fn only_whole_counts_are_lost() {
        let mut f = EncoderCountLoss::new(SensorChannel::EncoderLeft, 0.3);
        let mut rng = NoiseRng::new(1, 0);
        let mut seen = Vec::new();
        for count in 0..5 {
            let mut frame = left(count);
            f.on_sensors(true, 0.0, 0.0, &mut frame, &mut rng);
            seen.push(frame.encoder_left);
        }
        // Lost: 0, 0.3, 0.6, 0.9, 1.2 -> one count once a whole one has gone.
        assert_eq!(seen, [0, 1, 2, 3, 3]);
    }

    #[test]
    fn needs_an_encoder_and_a_fraction() {
        let link = crate::link::LinkKind::Wire.capabilities();
        let gyro = EncoderCountLoss::new(SensorChannel::Gyro, 0.1);
        assert_eq!(
            gyro.validate(link).unwrap_err(),
            "encoder_count_loss needs an encoder channel, got Gyro"
        );
        let much = EncoderCountLoss::new(SensorChannel::EncoderRight, 1.5);
        assert_eq!(
            much.validate(link).unwrap_err(),
            "fraction must be in [0, 1], got 1.5"
        );
        EncoderCountLoss::new(SensorChannel::EncoderRight, 1.0)
            .validate(link)
            .unwrap();
    }
}
