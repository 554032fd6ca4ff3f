//! The actuator fault: the power stage does not apply what was commanded. A dead band, a gain
//! and an offset, then the clip, in that order, because that is the order a real bridge
//! imposes them: small commands vanish in the driver, the gain and offset are the bridge's,
//! and the clip is its supply rail.

use super::FaultHook;
use super::check::finite;
use crate::link::LinkCapabilities;

pub(super) struct ActuatorFault {
    pub(super) gain: f64,
    pub(super) offset_v: f64,
    /// Commands with |v| below this give 0 V.
    pub(super) dead_band_v: f64,
    pub(super) saturation_v: Option<f64>,
}

impl FaultHook for ActuatorFault {
    fn validate(&self, _link: &LinkCapabilities) -> Result<(), String> {
        finite("gain", self.gain)?;
        finite("offset_v", self.offset_v)?;
        let dead_band_v = self.dead_band_v;
        if !(dead_band_v.is_finite() && dead_band_v >= 0.0) {
            return Err(format!("dead_band_v must be >= 0, got {dead_band_v}"));
        }
        // Also what keeps the clamp below from panicking.
        if let Some(s) = self.saturation_v
            && !(s.is_finite() && s > 0.0)
        {
            return Err(format!("saturation_v must be > 0, got {s}"));
        }
        Ok(())
    }

    fn on_voltage(&self, v: f64) -> f64 {
        let banded = if v.abs() < self.dead_band_v { 0.0 } else { v };
        let v = self.gain * banded + self.offset_v;
        match self.saturation_v {
            Some(s) => v.clamp(-s, s),
            None => v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::LinkKind;

    fn stage(
        gain: f64,
        offset_v: f64,
        dead_band_v: f64,
        saturation_v: Option<f64>,
    ) -> ActuatorFault {
        ActuatorFault {
            gain,
            offset_v,
            dead_band_v,
            saturation_v,
        }
    }

    #[test]
    fn dead_band_then_gain_and_offset_then_saturation() {
        let s = stage(2.0, 0.5, 1.0, Some(6.0));
        // Inside the dead band only the offset is left.
        assert_eq!(s.on_voltage(0.9), 0.5);
        assert_eq!(s.on_voltage(-0.9), 0.5);
        // The band's edge passes (|v| < band is what vanishes).
        assert_eq!(s.on_voltage(1.0), 2.5);
        assert_eq!(s.on_voltage(-2.0), -3.5);
        // Clipped after the gain and offset, both ways.
        assert_eq!(s.on_voltage(4.0), 6.0);
        assert_eq!(s.on_voltage(-4.0), -6.0);
        // No saturation: no clip.
        assert_eq!(stage(2.0, 0.0, 0.0, None).on_voltage(100.0), 200.0);
    }

    #[test]
    fn the_defaults_pass_the_command_through() {
        let s = stage(1.0, 0.0, 0.0, None);
        for v in [-12.0, -1e-9, 0.0, 3.3, 24.0] {
            assert_eq!(s.on_voltage(v), v);
        }
    }

    #[test]
    fn refuses_what_no_power_stage_does() {
        let link = LinkKind::InProcess.capabilities();
        let err = |s: ActuatorFault| s.validate(link).unwrap_err();
        assert_eq!(
            err(stage(f64::NAN, 0.0, 0.0, None)),
            "gain must be finite, got NaN"
        );
        assert_eq!(
            err(stage(1.0, f64::INFINITY, 0.0, None)),
            "offset_v must be finite, got inf"
        );
        assert_eq!(
            err(stage(1.0, 0.0, -1.0, None)),
            "dead_band_v must be >= 0, got -1"
        );
        assert_eq!(
            err(stage(1.0, 0.0, 0.0, Some(0.0))),
            "saturation_v must be > 0, got 0"
        );
        stage(0.0, -3.0, 2.0, Some(12.0)).validate(link).unwrap();
    }
}
