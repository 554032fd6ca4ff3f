//! Enumerated codes and bitmasks carried inside payloads.
//!
//! Enumerations keep an `Unknown(u8)` variant instead of failing to decode: a DUT
//! must be able to *refuse* a `Configure` with an observer it does not know, and a
//! rig must be able to *log* a fault code a newer firmware invented. Rejecting the
//! whole frame would turn both into silent timeouts. Bitmasks are plain newtypes
//! for the same reason: unknown bits survive a decode and are ignored by whoever
//! does not know them.

use core::ops::{BitAnd, BitOr, BitOrAssign};

/// Declares a `u8` code enum with an `Unknown(u8)` catch-all and lossless
/// conversions. `from_u8` is the only constructor of `Unknown`, so an `Unknown`
/// never holds a known code (which would encode fine but decode as the named
/// variant).
macro_rules! code_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $var:ident = $val:literal, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $var, )*
            /// A code this protocol version does not define. Kept (not rejected) so
            /// the receiver can report or refuse it; see the module docs.
            Unknown(u8),
        }

        impl $name {
            /// Decodes the wire octet; undefined codes become `Unknown`.
            pub const fn from_u8(v: u8) -> Self {
                match v {
                    $( $val => Self::$var, )*
                    other => Self::Unknown(other),
                }
            }

            /// The wire octet.
            pub const fn to_u8(self) -> u8 {
                match self {
                    $( Self::$var => $val, )*
                    Self::Unknown(v) => v,
                }
            }
        }

        impl From<u8> for $name {
            fn from(v: u8) -> Self {
                Self::from_u8(v)
            }
        }

        impl From<$name> for u8 {
            fn from(v: $name) -> u8 {
                v.to_u8()
            }
        }
    };
}

/// Declares a bitmask newtype with named single-bit constants and set operations.
macro_rules! bitmask {
    (
        $(#[$meta:meta])*
        pub struct $name:ident($int:ty) {
            $( $(#[$cmeta:meta])* const $flag:ident = $bit:literal; )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
        pub struct $name(pub $int);

        impl $name {
            $( $(#[$cmeta])* pub const $flag: Self = Self(1 << $bit); )*

            /// No bit set.
            pub const EMPTY: Self = Self(0);
            /// Every bit this protocol version defines.
            pub const ALL_KNOWN: Self = Self(0 $( | (1 << $bit) )*);

            /// The raw bits as sent on the wire.
            pub const fn bits(self) -> $int {
                self.0
            }

            /// True if every bit of `other` is set in `self`.
            pub const fn contains(self, other: Self) -> bool {
                self.0 & other.0 == other.0
            }

            /// True if no bit is set.
            pub const fn is_empty(self) -> bool {
                self.0 == 0
            }

            /// `self` with the bits of `other` added.
            pub const fn union(self, other: Self) -> Self {
                Self(self.0 | other.0)
            }

            /// Sets or clears the bits of `other`.
            pub fn set(&mut self, other: Self, on: bool) {
                if on {
                    self.0 |= other.0;
                } else {
                    self.0 &= !other.0;
                }
            }

            /// The bits this protocol version does not define (ignored by receivers).
            pub const fn unknown_bits(self) -> $int {
                self.0 & !Self::ALL_KNOWN.0
            }
        }

        impl BitOr for $name {
            type Output = Self;
            fn bitor(self, rhs: Self) -> Self {
                self.union(rhs)
            }
        }

        impl BitOrAssign for $name {
            fn bitor_assign(&mut self, rhs: Self) {
                self.0 |= rhs.0;
            }
        }

        impl BitAnd for $name {
            type Output = Self;
            fn bitand(self, rhs: Self) -> Self {
                Self(self.0 & rhs.0)
            }
        }
    };
}

bitmask! {
    /// DUT status, sent in every `ActuatorFrame` and `DutHeartbeat` (SPEC.md,
    /// "Status flags"). The rig's metrics (saturation fraction, HFMC activity,
    /// safe-state entry) are computed from these bits, not guessed from numbers.
    pub struct StatusFlags(u16) {
        /// The controller is closing the loop (after `Start`, until `Stop`,
        /// `Reset` or the safe state).
        const RUNNING = 0;
        /// The commanded voltage of at least one motor was clipped this cycle.
        const SATURATED = 1;
        /// The DUT is in its safe state (motors at 0 V) and needs `Reset`.
        const SAFE_STATE = 2;
        /// HFMC is enabled and the dead-zoned force is non-zero, so `phi_ref` moves.
        const HFMC_ACTIVE = 3;
        /// The DUT is estimating sensor biases; motors are held at 0 V meanwhile.
        const BIAS_CALIBRATING = 4;
        /// HFMC is enabled (by default or by `Configure`), active or not.
        const HFMC_ENABLED = 5;
        /// A gap in the rig's sequence numbers was seen since the previous reply.
        const SEQ_GAP = 6;
        /// The control computation of some cycle missed its deadline.
        const OVERRUN = 7;
        /// A `Fault` has been sent since the last `Reset`.
        const FAULT_LATCHED = 8;
    }
}

bitmask! {
    /// What a DUT supports, announced once in `HelloAck`. Adding a bit does not need
    /// a protocol version bump: an old rig ignores it, a new rig treats its absence
    /// as "not supported".
    pub struct Capabilities(u32) {
        /// Accepts `Configure` at all (without it every `Configure` is refused).
        const CONFIGURE = 0;
        /// Implements HFMC and honours `Configure.hfmc_enabled`.
        const HFMC = 1;
        /// Honours `Configure.observer`.
        const OBSERVER_SELECT = 2;
        /// Honours `Configure.observer_pole_mrad_s`.
        const OBSERVER_POLE = 3;
        /// Honours `Configure.h_gain_urad_per_ns`.
        const H_GAIN = 4;
        /// Honours `Configure.dead_zone_*`.
        const DEAD_ZONE = 5;
        /// `ActuatorFrame.fd_hat_mn` carries a real estimate (else it is 0).
        const TELEMETRY_FD = 6;
        /// `ActuatorFrame.theta_hat_urad` carries a real estimate (else it is 0).
        const TELEMETRY_TILT = 7;
        /// `ActuatorFrame.phi_ref_urad` carries the HFMC reference (else it is 0).
        const TELEMETRY_PHI_REF = 8;
        /// Sends `DutHeartbeat` while idle.
        const HEARTBEAT = 9;
        /// Performs bias calibration after `Start` and reports `BIAS_CALIBRATING`.
        const BIAS_CALIBRATION = 10;
    }
}

bitmask! {
    /// Which fields of a `Configure` are meant (`field_mask` on the wire), and which
    /// were applied (`ConfigureAck.applied_mask`). Bit numbers equal [`ConfigField`]
    /// codes.
    pub struct ConfigFields(u16) {
        /// `hfmc_enabled`.
        const HFMC_ENABLED = 0;
        /// `observer`.
        const OBSERVER = 1;
        /// `h_gain_urad_per_ns`.
        const H_GAIN = 2;
        /// `dead_zone_lower_mn` and `dead_zone_upper_mn` (always together).
        const DEAD_ZONE = 3;
        /// `observer_pole_mrad_s`.
        const OBSERVER_POLE = 4;
    }
}

code_enum! {
    /// Which reduced-order disturbance-observer gain L the DUT uses (see
    /// docs/model.md): all place the same pole, they differ in noise and
    /// model-error sensitivity, which is what a campaign compares.
    pub enum ObserverKind {
        /// L makes L*y the angular momentum about the wheel contact point
        /// (motor-parameter free; the recommended default).
        Moment = 0,
        /// Minimum-norm L (theta'' row).
        MinNorm = 1,
        /// Wheel row only.
        WheelRow = 2,
    }
}

code_enum! {
    /// `Command` verbs (SPEC.md, "Commands").
    pub enum CommandKind {
        /// Start closing the loop with the next `SensorFrame`.
        Start = 1,
        /// Stop: motors to 0 V, controller state kept for inspection.
        Stop = 2,
        /// Stop, re-initialise the controller, restore the firmware's default
        /// configuration, clear the safe state and the fault latch.
        Reset = 3,
    }
}

code_enum! {
    /// Why a `Configure` was refused (`ConfigureRefused.reason`).
    pub enum RefuseReason {
        /// No more specific reason.
        Unspecified = 0,
        /// The DUT lacks the capability for the field.
        Unsupported = 1,
        /// The value is outside the range the DUT accepts (or an unknown enum code).
        OutOfRange = 2,
        /// The fields contradict each other (e.g. dead-zone lower > upper).
        Inconsistent = 3,
        /// The controller is running; `Configure` is only accepted when stopped.
        Busy = 4,
        /// No successful `Hello` yet.
        NotReady = 5,
    }
}

code_enum! {
    /// Index of a `Configure` field, as named in `ConfigureRefused.field`.
    pub enum ConfigField {
        /// `hfmc_enabled`.
        HfmcEnabled = 0,
        /// `observer`.
        Observer = 1,
        /// `h_gain_urad_per_ns`.
        HGain = 2,
        /// `dead_zone_lower_mn` / `dead_zone_upper_mn`.
        DeadZone = 3,
        /// `observer_pole_mrad_s`.
        ObserverPole = 4,
    }
}

code_enum! {
    /// Fault codes (`Fault.code`); the meaning of `Fault.detail` depends on the code.
    pub enum FaultCode {
        /// No more specific code; `detail` is implementation-defined.
        Unspecified = 0,
        /// No `SensorFrame` within the watchdog while running; `detail` = ms since
        /// the last one. The DUT is now in its safe state.
        SensorTimeout = 1,
        /// The DUT's own tilt protection tripped; `detail` = |theta_hat| in urad.
        TiltLimit = 2,
        /// The control computation overran its period; `detail` = its duration in us.
        Overrun = 3,
        /// Implausible sensor data; `detail` = offset of the field in the payload.
        BadSensor = 4,
        /// A message not valid in the current state (e.g. `SensorFrame` before
        /// `Hello`, or an unknown message type); `detail` = the message type code.
        Protocol = 5,
        /// Internal firmware error; `detail` is implementation-defined.
        Internal = 6,
    }
}

code_enum! {
    /// Outcome of the handshake (`HelloAck.status`).
    pub enum HelloStatus {
        /// Accepted: the DUT will run with the rig's rate and sensor scales.
        Ok = 0,
        /// The DUT does not speak the rig's protocol version; compare
        /// `HelloAck.protocol_version`.
        VersionUnsupported = 1,
        /// The DUT cannot run at `Hello.sample_rate_hz`.
        RateUnsupported = 2,
        /// The DUT cannot work with the announced sensor scales.
        ScaleUnsupported = 3,
    }
}
