//! `can-protocol`: the one definition of the CAN FD frames between the HIL plant and the
//! controller node (11-bit identifiers, bit-rate switch, 1 Mbit/s nominal / 5 Mbit/s data,
//! one control cycle = 1 ms).
//!
//! - [`frames`]: the frame table ([`DEFS`], one `const` signal table per frame), typed
//!   messages, [`Message::encode`] (saturating, flagged) and [`Message::decode`] (checked).
//! - [`field`]: named signal indices per frame (`field::torque_cmd::U1_NM`).
//! - [`id`]: the 11-bit identifier type [`StandardId`].
//! - [`e2e`]: alive counters and the receiver-side [`E2eChecker`].
//! - [`crc`]: CRC-8/SAE-J1850 over data ID and payload.
//! - [`bus_load`]: worst-case bus load computed from the table.
//! - [`codes`]: wire enums and error codes.
//! - [`uart`]: framing of CAN FD frames over a byte stream (the QEMU board's UART).
//!
//! # Contract
//!
//! - [`Message::encode`] never fails: a value outside its signal's range is clamped and
//!   flagged in [`EncodeReport::saturated`] (bit i for signal i, see [`field`]), a NaN is sent
//!   as the invalid marker and flagged in [`EncodeReport::nan`] (the receiver then rejects the
//!   frame); nothing wraps.
//! - A [`RawFrame`]'s identifier is a [`StandardId`], 11 bits by construction: an identifier
//!   from outside is checked once, by [`StandardId::new`], where it enters; the frame table's
//!   are checked by the compiler.
//! - [`FrameView::new`] succeeds only for a known identifier with that frame's exact length; it
//!   computes the CRC check once.
//! - [`Message::decode`] never panics, for any identifier and bytes: every problem is a
//!   [`DecodeError`] (unknown id, wrong length, bad CRC, reserved bits set, invalid marker, out of
//!   range, bad enum code).
//!
//! ```
//! use can_protocol::field::torque_cmd::{U2_NM, U3_NM};
//! use can_protocol::{DecodeError, FrameKind, FrameView, Message, RawFrame, StandardId, TorqueCmd};
//!
//! // Encode saturates and flags: 900 N·m is beyond the ±500 N·m of the torque signal.
//! let cmd = Message::TorqueCmd(TorqueCmd { cycle: 7, u_nm: [1.5, -900.0, f32::NAN, 0.0] });
//! let e = cmd.encode(3);
//! assert_eq!((e.report.saturated, e.report.nan), (1 << U2_NM, 1 << U3_NM));
//! // ... and the receiver refuses the NaN (sent as the invalid marker) instead of using it.
//! assert_eq!(Message::decode(&e.frame), Err(DecodeError::InvalidSignal));
//!
//! // A clean frame round-trips, with its alive counter.
//! let ok = Message::TorqueCmd(TorqueCmd { cycle: 7, u_nm: [1.5, -2.0, 0.25, 0.0] }).encode(3);
//! assert!(ok.report.is_clean());
//! let view = FrameView::new(&ok.frame).unwrap();
//! assert_eq!((view.kind(), view.counter()), (FrameKind::TorqueCmd, 3));
//! let d = view.decode().unwrap();
//! assert_eq!(d.message, Message::TorqueCmd(TorqueCmd { cycle: 7, u_nm: [1.5, -2.0, 0.25, 0.0] }));
//!
//! // FrameView::new checks identifier and length; decode never panics on garbage.
//! let short = RawFrame::new(FrameKind::TorqueCmd.id(), &[0; 8]).unwrap();
//! assert_eq!(FrameView::new(&short).err(), Some(DecodeError::WrongLength));
//! for id in [0x000, 0x110, 0x7FF].map(|raw| StandardId::new(raw).unwrap()) {
//!     for len in [0, 8, 16, 64] {
//!         let _ = Message::decode(&RawFrame::new(id, &vec![0xFF; len]).unwrap());
//!     }
//! }
//! ```
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bus_load;
pub mod codes;
pub mod crc;
pub mod dbc;
pub mod e2e;
pub mod field;
pub mod frames;
pub mod id;
pub mod raw;
pub mod signal;
pub mod uart;

pub use codes::{CommandKind, DecodeError, FaultCode, NodeState, RejectReason};
pub use e2e::{E2eChecker, E2eStatus, TxCounter};
pub use frames::{
    cycle_of_tag, encode_sensor_set, Arm, Command, CommandAck, CycleFollower, CycleStart, Decoded,
    EncodeReport, Encoded, Fault, Forces, FrameDef, FrameKind, FrameView, Heartbeat, JointState,
    Message, Status, StepCost, Telemetry, TorqueCmd, CYCLE_US, DEFS, LOW_RATE_PERIOD,
    STEP_COST_NOT_AVAILABLE,
};
pub use id::StandardId;
pub use raw::{RawFrame, RawFrameError, MAX_DATA_LEN};
pub use signal::{EncodeFlag, Schedule, Sender, Signal, SignalKind};
