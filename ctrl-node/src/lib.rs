//! `ctrl-node`: the controller node, written once for the MCU image, the QEMU image, the host
//! SIL controller and tests. No HAL, no alloc, no std: frames come in through
//! [`Node::on_frame`], time through [`Node::tick`], frames go out through a [`FrameSink`].
//!
//! - [`state`]: the CiA 402-style state machine (Init → Ready → Running → Fault).
//! - [`assembler`]: pairing of the four sensor frames of one cycle.
//! - [`node`]: E2E checks, reject counting, watchdog, scheduling of the output frames.
//! - [`clock`]: the node's time (wall clock, or the plant's time in lockstep sessions).
//! - [`law`]: the control-law trait ([`ctrl_core::Controller`] implements it).
//! - [`supervisor`]: the loop supervisor (divergence, lift-off, long torque saturation).
//! - [`can_bus`]: the CAN controller's error states, bus-off fault and recovery.
//! - [`faults`]: the table of fault classes (docs/protocol.md, "Fault classes").
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod assembler;
pub mod can_bus;
pub mod clock;
pub mod faults;
pub mod law;
pub mod node;
pub mod sink;
pub mod state;
pub mod supervisor;

pub use assembler::SensorSet;
pub use clock::{ClockMode, NodeClock};
pub use law::ControlLaw;
pub use node::{Counters, Node, NodeConfig, DEFAULT_WATCHDOG_CYCLES};
pub use sink::{FrameBuf, FrameSink};
pub use state::StateMachine;
pub use supervisor::{Supervisor, SupervisorConfig};
