//! The sensor fault: one channel reads wrong over the window (bias, drift, extra noise, stuck
//! or dropped out), in the raw LSB the DUT receives. Nothing of it outlives the window: a
//! stuck sensor freezes afresh at each window's start, unlike the encoder's lost counts.

use super::check::finite;
use super::{FaultHook, SensorChannel};
use crate::link::LinkCapabilities;
use wiprig_plant_emulator::rng::NoiseRng;
use wiprig_protocol::SensorFrame;

pub(super) struct SensorFault {
    channel: SensorChannel,
    bias_lsb: f64,
    drift_lsb_per_s: f64,
    noise_lsb: f64,
    stuck: bool,
    dropout: bool,
    /// The value a stuck fault froze at, from its first active sample; `None` outside.
    stuck_at: Option<f64>,
}

impl SensorFault {
    pub(super) fn new(
        channel: SensorChannel,
        bias_lsb: f64,
        drift_lsb_per_s: f64,
        noise_lsb: f64,
        stuck: bool,
        dropout: bool,
    ) -> Self {
        Self {
            channel,
            bias_lsb,
            drift_lsb_per_s,
            noise_lsb,
            stuck,
            dropout,
            stuck_at: None,
        }
    }
}

impl FaultHook for SensorFault {
    fn validate(&self, _link: &LinkCapabilities) -> Result<(), String> {
        finite("bias_lsb", self.bias_lsb)?;
        finite("drift_lsb_per_s", self.drift_lsb_per_s)?;
        let noise_lsb = self.noise_lsb;
        if !(noise_lsb.is_finite() && noise_lsb >= 0.0) {
            return Err(format!("noise_lsb must be >= 0, got {noise_lsb}"));
        }
        if self.stuck && self.dropout {
            return Err("stuck and dropout cannot both be set".into());
        }
        let nothing = self.bias_lsb == 0.0
            && self.drift_lsb_per_s == 0.0
            && noise_lsb == 0.0
            && !self.stuck
            && !self.dropout;
        if nothing {
            return Err(
                "a sensor fault must set bias_lsb, drift_lsb_per_s, noise_lsb, stuck or dropout"
                    .into(),
            );
        }
        Ok(())
    }

    /// Dropout wins over everything, then stuck; only a moving (neither) reading with
    /// `noise_lsb > 0` draws, one gaussian per active sample, so that a stuck or silent
    /// sensor leaves the shared stream where it was.
    fn on_sensors(
        &mut self,
        active: bool,
        t: f64,
        from_s: f64,
        frame: &mut SensorFrame,
        rng: &mut NoiseRng,
    ) {
        if !active {
            self.stuck_at = None;
            return;
        }
        let clean = self.channel.read(frame);
        let value = if self.dropout {
            0.0
        } else if self.stuck {
            *self.stuck_at.get_or_insert(clean)
        } else {
            let noise = if self.noise_lsb > 0.0 {
                self.noise_lsb * rng.gaussian()
            } else {
                0.0
            };
            clean + self.bias_lsb + self.drift_lsb_per_s * (t - from_s) + noise
        };
        self.channel.write(frame, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gyro(v: i16) -> SensorFrame {
        SensorFrame {
            gyro: v,
            ..SensorFrame::default()
        }
    }

    fn stuck() -> SensorFault {
        SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, 0.0, true, false)
    }

    #[test]
    fn a_stuck_sensor_freezes_at_each_window_start_afresh() {
        let mut f = stuck();
        let mut rng = NoiseRng::new(1, 0);
        let mut step = |f: &mut SensorFault, active: bool, v: i16| {
            let mut frame = gyro(v);
            f.on_sensors(active, 0.0, 0.0, &mut frame, &mut rng);
            frame.gyro
        };
        assert_eq!(step(&mut f, true, 10), 10);
        assert_eq!(step(&mut f, true, 20), 10);
        // Outside the window the sensor reads true, and forgets the frozen value.
        assert_eq!(step(&mut f, false, 30), 30);
        assert_eq!(step(&mut f, true, 40), 40);
        assert_eq!(step(&mut f, true, 50), 40);
    }

    #[test]
    fn only_an_active_noisy_reading_draws_from_the_shared_stream() {
        let mut rng = NoiseRng::new(3, 0);
        let mut reference = NoiseRng::new(3, 0);
        let mut frame = gyro(0);
        let mut noisy_stuck = SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, 5.0, true, false);
        let mut noisy = SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, 5.0, false, false);
        noisy_stuck.on_sensors(true, 0.0, 0.0, &mut frame, &mut rng);
        noisy.on_sensors(false, 0.0, 0.0, &mut frame, &mut rng);
        assert_eq!(rng.uniform(), reference.uniform(), "nothing drawn");
        noisy.on_sensors(true, 0.0, 0.0, &mut frame, &mut rng);
        reference.gaussian();
        assert_eq!(rng.uniform(), reference.uniform(), "one gaussian drawn");
    }

    #[test]
    fn drift_grows_from_the_window_start() {
        let mut f = SensorFault::new(SensorChannel::AccelX, 1.0, 10.0, 0.0, false, false);
        let mut rng = NoiseRng::new(1, 0);
        let mut frame = SensorFrame::default();
        f.on_sensors(true, 2.5, 2.0, &mut frame, &mut rng);
        assert_eq!(frame.accel_x, 6);
    }

    #[test]
    fn a_fault_that_does_nothing_or_contradicts_itself_is_refused() {
        let link = crate::link::LinkKind::InProcess.capabilities();
        let none = SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, 0.0, false, false);
        assert_eq!(
            none.validate(link).unwrap_err(),
            "a sensor fault must set bias_lsb, drift_lsb_per_s, noise_lsb, stuck or dropout"
        );
        let both = SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, 0.0, true, true);
        assert_eq!(
            both.validate(link).unwrap_err(),
            "stuck and dropout cannot both be set"
        );
        let noise = SensorFault::new(SensorChannel::Gyro, 0.0, 0.0, -1.0, false, false);
        assert_eq!(
            noise.validate(link).unwrap_err(),
            "noise_lsb must be >= 0, got -1"
        );
        stuck().validate(link).unwrap();
    }
}
