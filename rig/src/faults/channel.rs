//! The raw sensor channels a fault can name, and how a fault reads and writes one in a frame.
//! Shared by the sensor fault and the encoder count loss, which both rewrite a channel.

use serde::{Deserialize, Serialize};
use wiprig_protocol::SensorFrame;

/// A raw sensor channel of the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorChannel {
    Gyro,
    AccelX,
    AccelZ,
    EncoderLeft,
    EncoderRight,
}

impl SensorChannel {
    /// Whether this is a wheel encoder (a counter) rather than an inertial register.
    pub(super) fn is_encoder(self) -> bool {
        matches!(
            self,
            SensorChannel::EncoderLeft | SensorChannel::EncoderRight
        )
    }

    /// The channel's value in `f`, in its raw LSB.
    pub(super) fn read(self, f: &SensorFrame) -> f64 {
        match self {
            SensorChannel::Gyro => f64::from(f.gyro),
            SensorChannel::AccelX => f64::from(f.accel_x),
            SensorChannel::AccelZ => f64::from(f.accel_z),
            SensorChannel::EncoderLeft => f64::from(f.encoder_left),
            SensorChannel::EncoderRight => f64::from(f.encoder_right),
        }
    }

    /// Writes `v` (rounded) into the channel of `f`. Saturates like the sensor's own register
    /// would; encoders wrap as counters do.
    pub(super) fn write(self, f: &mut SensorFrame, v: f64) {
        let i16_of = |v: f64| v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        let i32_wrapping = |v: f64| (v.round() as i64) as i32;
        match self {
            SensorChannel::Gyro => f.gyro = i16_of(v),
            SensorChannel::AccelX => f.accel_x = i16_of(v),
            SensorChannel::AccelZ => f.accel_z = i16_of(v),
            SensorChannel::EncoderLeft => f.encoder_left = i32_wrapping(v),
            SensorChannel::EncoderRight => f.encoder_right = i32_wrapping(v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registers_saturate_and_encoders_wrap() {
        let mut f = SensorFrame::default();
        SensorChannel::Gyro.write(&mut f, 1e6);
        SensorChannel::AccelX.write(&mut f, -1e6);
        SensorChannel::EncoderLeft.write(&mut f, f64::from(i32::MAX) + 1.0);
        assert_eq!((f.gyro, f.accel_x), (i16::MAX, i16::MIN));
        assert_eq!(f.encoder_left, i32::MIN);
        assert_eq!(SensorChannel::EncoderLeft.read(&f), f64::from(i32::MIN));
    }
}
