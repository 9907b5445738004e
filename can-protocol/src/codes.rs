//! Enumerations and error codes that travel on the wire. Every variant has a fixed numeric
//! code; codes are never reused or renumbered.

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $c:literal,)+ }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[cfg_attr(feature = "defmt", derive(defmt::Format))]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $v = $c,)+ }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$v,)+];
            /// The largest code in use (the signal's maximum on the wire; variants are listed
            /// in code order, so it is the last one's).
            pub const MAX_CODE: u8 = Self::ALL[Self::ALL.len() - 1] as u8;
            /// The fixed code that goes on the wire.
            pub const fn code(self) -> u8 {
                self as u8
            }
            /// The variant with wire code `code`, if there is one.
            pub const fn from_code(code: u8) -> Option<Self> {
                match code {
                    $($c => Some($name::$v),)+
                    _ => None,
                }
            }
        }
    };
}

wire_enum! {
    /// Drive state of a node (controller or HIL), in the spirit of the CiA 402 drive states.
    NodeState {
        /// Powered up, waiting for the first complete, valid sensor set ("not ready to switch on").
        Init = 0,
        /// Sensor data flowing, torque off, waiting for `Start` ("switched on", not enabled).
        Ready = 1,
        /// Control law running, torques commanded ("operation enabled").
        Running = 2,
        /// Latched fault, torque off until `FaultReset` ("fault").
        Fault = 3,
    }
}

wire_enum! {
    /// A command the HIL (or an operator) sends to the controller.
    CommandKind {
        /// Ready → Running: reset the controller and start the control law.
        Start = 1,
        /// Running → Ready: torque off.
        Stop = 2,
        /// Fault → Init: clear the latched fault.
        FaultReset = 3,
        /// Hysteresis compensation on (paper eq. 40).
        CompensationOn = 4,
        /// Hysteresis compensation off (τ_d = w_d).
        CompensationOff = 5,
    }
}

wire_enum! {
    /// Why the controller is (or went) in `Fault`. Hard faults only; "limit active" is a status flag.
    FaultCode {
        /// No fault.
        None = 0,
        /// Watchdog: no complete, valid sensor set for the configured number of cycles.
        SensorTimeout = 1,
        /// The control law produced a non-finite torque.
        ControlOutputInvalid = 2,
        /// The CAN controller went bus-off (reported by the firmware).
        BusOff = 3,
        /// The control step overran its cycle (reported by the firmware).
        CycleOverrun = 4,
        /// Supervisor: the object's position error against the reference the law tracks stayed
        /// beyond `SupervisorConfig::pos_err_bound_m` for `pos_err_time_s`.
        TrackingDiverged = 5,
        /// Supervisor: the contact-force error |λ − λ_d| stayed beyond
        /// `SupervisorConfig::lambda_err_bound_n` for `lambda_err_time_s`.
        ContactForceDiverged = 6,
        /// Supervisor: the measured contact force λ stayed below
        /// `SupervisorConfig::lambda_min_safe_n` for `lambda_low_time_s` (the object lifting off).
        ContactLost = 7,
        /// Supervisor: a motor torque stayed at its limit for `torque_limit_time_s` (a short
        /// "limit active" is the Status flag `torque_limited`, not a fault).
        TorqueSaturated = 8,
        /// The control law reported a singular model term (an arm's Jacobian is singular:
        /// the task-space law cannot be evaluated).
        ModelSingular = 9,
        /// The control law reported a non-finite intermediate result (NaN or ±∞ in w_d, τ_d or
        /// the command filter), even where the saturated torque itself looked finite.
        ModelNonFinite = 10,
    }
}

wire_enum! {
    /// Why a received frame was rejected (counted per reason, last one reported in `Status`).
    /// Codes 1..=7 are the [`DecodeError`] codes.
    RejectReason {
        /// The identifier is not one of the protocol's frames.
        UnknownId = 1,
        /// The payload length differs from the frame's defined length.
        WrongLength = 2,
        /// The E2E CRC does not match (corrupted frame).
        BadCrc = 3,
        /// A signal carries the invalid marker (the sender encoded NaN).
        InvalidSignal = 4,
        /// A signal's raw value lies outside its documented range.
        OutOfRange = 5,
        /// An enumeration field has no defined meaning.
        BadEnum = 6,
        /// Reserved (unused) bits are not zero.
        ReservedBits = 7,
        /// The alive counter did not advance (duplicated frame).
        Repeated = 8,
        /// The alive counter jumped back or too far (stale or replayed frame).
        WrongSequence = 9,
        /// A sensor frame's alive counter does not match the current cycle.
        CycleMismatch = 10,
        /// A valid protocol frame that this node does not accept (e.g. its own output frames).
        UnexpectedFrame = 11,
        /// A command that is not allowed in the current state.
        CommandRejected = 12,
        /// A sensor value the physics rules out although it decodes: at an end of its range
        /// (where the sender saturates what it cannot represent, +∞ among it), or a position
        /// that moved further in one cycle than the velocity range allows.
        Implausible = 13,
    }
}

wire_enum! {
    /// Every way a frame can fail to decode.
    DecodeError {
        /// The identifier is not one of the protocol's frames.
        UnknownId = 1,
        /// The payload length differs from the frame's defined length.
        WrongLength = 2,
        /// The E2E CRC does not match.
        BadCrc = 3,
        /// A signal carries the invalid marker (the sender encoded NaN).
        InvalidSignal = 4,
        /// A signal's raw value lies outside its documented range.
        OutOfRange = 5,
        /// An enumeration field has no defined meaning.
        BadEnum = 6,
        /// Reserved (unused) bits are not zero.
        ReservedBits = 7,
    }
}

impl From<DecodeError> for RejectReason {
    fn from(e: DecodeError) -> Self {
        match e {
            DecodeError::UnknownId => RejectReason::UnknownId,
            DecodeError::WrongLength => RejectReason::WrongLength,
            DecodeError::BadCrc => RejectReason::BadCrc,
            DecodeError::InvalidSignal => RejectReason::InvalidSignal,
            DecodeError::OutOfRange => RejectReason::OutOfRange,
            DecodeError::BadEnum => RejectReason::BadEnum,
            DecodeError::ReservedBits => RejectReason::ReservedBits,
        }
    }
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self, f)
    }
}

impl core::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_are_fixed() {
        for &s in NodeState::ALL {
            assert_eq!(NodeState::from_code(s.code()), Some(s));
        }
        for &c in CommandKind::ALL {
            assert_eq!(CommandKind::from_code(c.code()), Some(c));
        }
        for &c in FaultCode::ALL {
            assert_eq!(FaultCode::from_code(c.code()), Some(c));
        }
        for &r in RejectReason::ALL {
            assert_eq!(RejectReason::from_code(r.code()), Some(r));
        }
        assert_eq!(NodeState::from_code(4), None);
        assert_eq!(CommandKind::from_code(0), None);
        assert_eq!(RejectReason::from_code(0), None);
        // Wire codes are part of the protocol (docs/protocol.md); pin a few.
        assert_eq!(FaultCode::SensorTimeout.code(), 1);
        assert_eq!(FaultCode::CycleOverrun.code(), 4);
        assert_eq!(FaultCode::TrackingDiverged.code(), 5);
        assert_eq!(FaultCode::ContactForceDiverged.code(), 6);
        assert_eq!(FaultCode::ContactLost.code(), 7);
        assert_eq!(FaultCode::TorqueSaturated.code(), 8);
        assert_eq!(FaultCode::ModelSingular.code(), 9);
        assert_eq!(FaultCode::ModelNonFinite.code(), 10);
        assert_eq!(FaultCode::from_code(11), None);
        assert_eq!(RejectReason::BadCrc.code(), 3);
        assert_eq!(RejectReason::CommandRejected.code(), 12);
        assert_eq!(RejectReason::Implausible.code(), 13);
    }

    #[test]
    fn decode_error_codes_equal_reject_codes() {
        for &e in DecodeError::ALL {
            assert_eq!(RejectReason::from(e).code(), e.code());
        }
    }
}
