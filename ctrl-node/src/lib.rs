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
//!
//! # Contract: the call order
//!
//! The node does no I/O and reads no clock; its driver (the firmware's main loop, the host SIL
//! process, the inline session) calls, on every pass of its loop:
//!
//! 1. [`Node::tick`]`(now_us, out)` — the watchdog and the timed frames (heartbeat, status);
//!    idempotent at a fixed `now_us`;
//! 2. [`Node::receive`]`(frame, out)` for each received frame — checks it (E2E, ranges), and
//!    when it completes the sensor set of a cycle runs the control step and queues `TorqueCmd`
//!    (returns `true`); the driver sends that at once;
//! 3. after a `true`, [`Node::send_deferred`]`(out)` — the cycle's other frames (Telemetry,
//!    Heartbeat, Status), after the torque on the bus.
//!
//! [`Node::on_frame`] is `receive` followed by `send_deferred`, for drivers that need no split.
//!
//! ```
//! use can_protocol::{encode_sensor_set, Arm, Command, CommandKind, Forces, FrameKind, JointState,
//!                    Message, NodeState, RawFrame, TxCounter};
//! use ctrl_core::ControllerConfig;
//! use ctrl_node::{Node, NodeConfig};
//!
//! let mut node = Node::with_controller(NodeConfig::default(), ControllerConfig::default());
//! let joint = |arm| JointState { arm, q_rad: [0.3, -0.3], qd_rad_s: [0.0; 2],
//!                                qm_rad: [0.31, -0.31], qmd_rad_s: [0.0; 2] };
//! let forces = Forces { fe_n: [10.0, 0.0, -10.0, 0.0], lambda_n: 10.0 };
//! let set = |k: u32| encode_sensor_set(k, k * 1000, &[joint(Arm::Arm1), joint(Arm::Arm2)], &forces);
//! let mut sent: Vec<RawFrame> = Vec::new();
//! let mut now_us = 5_000_000;
//! let mut cycle = |node: &mut Node, k: u32, sent: &mut Vec<RawFrame>| {
//!     node.tick(now_us, &mut |f| sent.push(f));
//!     for e in set(k) {
//!         if node.receive(&e.frame, &mut |f| sent.push(f)) {
//!             node.send_deferred(&mut |f| sent.push(f));
//!         }
//!     }
//!     now_us += 1000;
//! };
//! cycle(&mut node, 1000, &mut sent); // data arrives: Init -> Ready
//! assert_eq!(node.state(), NodeState::Ready);
//! let start = Message::Command(Command { command: CommandKind::Start });
//! node.receive(&start.encode(TxCounter::new().next_counter()).frame, &mut |f| sent.push(f));
//! assert_eq!(node.state(), NodeState::Running);
//! sent.clear();
//! cycle(&mut node, 1002, &mut sent); // an even cycle: torque, then Telemetry
//! let kinds: Vec<_> = sent.iter().map(|f| FrameKind::from_id(f.id()).unwrap()).collect();
//! assert_eq!(kinds[..2], [FrameKind::TorqueCmd, FrameKind::Telemetry]);
//! assert_eq!(node.control_steps(), 1);
//! ```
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
