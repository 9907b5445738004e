//! `can-protocol`: the one definition of the CAN FD frames between the HIL plant and the
//! controller node (11-bit identifiers, bit-rate switch, 1 Mbit/s nominal / 5 Mbit/s data,
//! one control cycle = 1 ms).
//!
//! - [`frames`]: the frame table ([`DEFS`], one `const` signal table per frame), typed
//!   messages, [`Message::encode`] (saturating, flagged) and [`Message::decode`] (checked).
//! - [`field`]: named signal indices per frame (`field::torque_cmd::U1_NM`).
//! - [`e2e`]: alive counters and the receiver-side [`E2eChecker`].
//! - [`crc`]: CRC-8/SAE-J1850 over data ID and payload.
//! - [`bus_load`]: worst-case bus load computed from the table.
//! - [`doc_tables`]: the signal and bus-load tables of `docs/protocol.md`, from the table.
//! - [`codes`]: wire enums and error codes.
//! - [`uart`]: framing of CAN FD frames over a byte stream (the QEMU board's UART).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bus_load;
pub mod codes;
pub mod crc;
pub mod dbc;
pub mod doc_tables;
pub mod e2e;
pub mod field;
pub mod frames;
pub mod raw;
pub mod signal;
pub mod uart;

pub use codes::{CommandKind, DecodeError, FaultCode, NodeState, RejectReason};
pub use e2e::{E2eChecker, E2eStatus, TxCounter};
pub use frames::{
    encode_sensor_set, Arm, Command, CycleStart, Decoded, EncodeReport, Encoded, Fault, Forces,
    FrameDef, FrameKind, FrameView, Heartbeat, JointState, Message, Status, Telemetry, TorqueCmd,
    CYCLE_US, DEFS, LOW_RATE_PERIOD,
};
pub use raw::{RawFrame, RawFrameError, MAX_DATA_LEN};
pub use signal::{EncodeFlag, Schedule, Sender, Signal, SignalKind};
