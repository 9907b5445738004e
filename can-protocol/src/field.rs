//! Named signal indices per frame, in the style of smoltcp's `wire::*::field`: each frame's
//! module gives every signal of its table in [`crate::frames`] (`*_SIGS`) a constant index,
//! so that encode, decode and the node address signals by name at no runtime cost. The test
//! `field_names_match_the_frame_table` checks every name and index against the table; a signal
//! added to a table without its field here fails it.
//!
//! Every frame starts with [`CRC`] (index 0) and [`ALIVE_COUNTER`] (index 1).

/// Index of the CRC-8 signal in every frame.
pub const CRC: usize = 0;
/// Index of the alive counter in every frame.
pub const ALIVE_COUNTER: usize = 1;

macro_rules! fields {
    ($(#[$doc:meta])* $frame:ident { $($name:ident = $idx:expr),* $(,)? }) => {
        $(#[$doc])*
        pub mod $frame {
            $(
                #[doc = concat!("Index of the signal `", stringify!($name), "` (lower case in the table).")]
                pub const $name: usize = $idx;
            )*
            /// Every signal of the frame as (constant name, index), CRC and counter first.
            pub const ALL: &[(&str, usize)] = &[
                ("CRC", super::CRC),
                ("ALIVE_COUNTER", super::ALIVE_COUNTER),
                $((stringify!($name), $idx)),*
            ];
        }
    };
}

fields!(
    /// `CycleStart`.
    cycle_start { CYCLE = 2, SIM_TIME_US = 3 }
);
fields!(
    /// `JointStateArm1` and `JointStateArm2` (one table).
    joint_state {
        Q1_RAD = 2, Q2_RAD = 3, QD1_RAD_S = 4, QD2_RAD_S = 5,
        QM1_RAD = 6, QM2_RAD = 7, QMD1_RAD_S = 8, QMD2_RAD_S = 9,
    }
);
fields!(
    /// `Forces`.
    forces { FE1X_N = 2, FE1Y_N = 3, FE2X_N = 4, FE2Y_N = 5, LAMBDA_N = 6 }
);
fields!(
    /// `TorqueCmd`.
    torque_cmd { CYCLE = 2, U1_NM = 3, U2_NM = 4, U3_NM = 5, U4_NM = 6 }
);
fields!(
    /// `Telemetry`.
    telemetry {
        E_M = 2, ED_M_S = 3, E_LAMBDA_N = 4, E_FI1_N = 5, E_FI2_N = 6, E_FI3_N = 7, E_FI4_N = 8,
    }
);
fields!(
    /// `HeartbeatCtrl` and `HeartbeatHil` (one table).
    heartbeat { STATE = 2, COUNT = 3 }
);
fields!(
    /// `Status`.
    status {
        STATE = 2, FAULT_CODE = 3, COMPENSATION_ON = 4, TORQUE_LIMITED = 5, SYNCED = 6,
        GAIN_A0 = 7, GAIN_A1 = 8, GAIN_A2 = 9, LAST_REJECT = 10, REJECT_COUNT = 11,
        LOST_COUNT = 12, SUPERVISOR_TRIPS = 13, STEP_MEAN_CYCLES = 14, STEP_MAX_CYCLES = 15,
        STEPS_OVER_BUDGET = 16,
    }
);
fields!(
    /// `CommandAck`.
    command_ack { COMMAND = 2, COMMAND_COUNTER = 3, RESULT = 4, STATE = 5 }
);
fields!(
    /// `Command`.
    command { COMMAND = 2 }
);
fields!(
    /// `Fault`.
    fault { FAULT_CODE = 2, CYCLE = 3 }
);

#[cfg(test)]
mod tests {
    use crate::FrameKind;

    #[test]
    fn field_names_match_the_frame_table() {
        let all: [(FrameKind, &[(&str, usize)]); 12] = [
            (FrameKind::Fault, super::fault::ALL),
            (FrameKind::Command, super::command::ALL),
            (FrameKind::CycleStart, super::cycle_start::ALL),
            (FrameKind::JointStateArm1, super::joint_state::ALL),
            (FrameKind::JointStateArm2, super::joint_state::ALL),
            (FrameKind::Forces, super::forces::ALL),
            (FrameKind::TorqueCmd, super::torque_cmd::ALL),
            (FrameKind::HeartbeatCtrl, super::heartbeat::ALL),
            (FrameKind::HeartbeatHil, super::heartbeat::ALL),
            (FrameKind::Status, super::status::ALL),
            (FrameKind::Telemetry, super::telemetry::ALL),
            (FrameKind::CommandAck, super::command_ack::ALL),
        ];
        for k in FrameKind::ALL {
            let fields = all.iter().find(|(f, _)| *f == k).map(|(_, a)| *a);
            let fields = fields.unwrap_or_else(|| panic!("{:?} has no field module", k));
            let sigs = k.def().signals;
            assert_eq!(
                fields.len(),
                sigs.len(),
                "{:?}: a signal without a field",
                k
            );
            for &(name, idx) in fields {
                assert!(
                    sigs[idx].name.eq_ignore_ascii_case(name),
                    "{:?}: field {name} = {idx} is signal {}",
                    k,
                    sigs[idx].name
                );
            }
        }
    }
}
