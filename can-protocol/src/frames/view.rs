//! Checked views of received frames, and a bus observer's notion of the cycle.

use super::*;
use crate::codes::{CommandKind, DecodeError, RejectReason};
use crate::field::{
    command, command_ack, cycle_start, fault, forces, heartbeat, joint_state, status, telemetry,
    torque_cmd,
};
use crate::signal::Sender;
use crate::RawFrame;

/// What a bus observer (a log decoder, a monitor) knows of the cycle: the cycle of the last
/// `CycleStart` with a good CRC, the reference for checking cycle-bound frames
/// ([`FrameView::in_cycle`]). It follows the HIL's stream without judging it (no continuity
/// check: that is the receiving node's job).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleFollower(Option<u32>);

impl CycleFollower {
    /// Nothing seen yet.
    pub const fn new() -> Self {
        Self(None)
    }
    /// The cycle of the last good `CycleStart`.
    pub fn cycle(&self) -> Option<u32> {
        self.0
    }
    /// The cycle a cycle-bound frame with tag `tag` is checked in: [`cycle_of_tag`] next to the
    /// last `CycleStart`, or `tag` itself before any (as [`FrameView::new`] checks it).
    pub fn cycle_of(&self, tag: u8) -> u32 {
        self.0.map_or(u32::from(tag), |k| cycle_of_tag(tag, k))
    }
    /// A view of `raw` (cycle-bound frames checked in the cycle their tag gives next to the
    /// last `CycleStart`, or as a frame of a cycle below 256 before any); a good `CycleStart`
    /// becomes the reference.
    pub fn view<'a>(&mut self, raw: &'a RawFrame) -> Result<FrameView<'a>, DecodeError> {
        let v = match self.0 {
            Some(k) => FrameView::in_cycle(raw, k),
            None => FrameView::new(raw),
        }?;
        if v.kind() == FrameKind::CycleStart && v.crc_ok() {
            if let Ok(Message::CycleStart(cs)) = v.decode().map(|d| d.message) {
                self.0 = Some(cs.cycle);
            }
        }
        Ok(v)
    }
}

/// A raw frame whose identifier is a protocol frame and whose length is that frame's length.
/// The signal values are not yet checked; the CRC is computed once here (the receiver's E2E
/// check and [`FrameView::decode`] both ask for it).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    def: &'static FrameDef,
    raw: &'a RawFrame,
    crc_ok: bool,
}

impl<'a> FrameView<'a> {
    /// Check identifier and length. A cycle-bound frame ([`FrameKind::cycle_bound`]) is
    /// checked as a frame of the cycle below 256 its tag names (the CRC's cycle high bits 0,
    /// as [`Message::encode`] makes it); a receiver that knows its cycle uses
    /// [`FrameView::in_cycle`].
    pub fn new(raw: &'a RawFrame) -> Result<Self, DecodeError> {
        Self::checked(raw, None)
    }
    /// [`FrameView::new`] for a receiver in cycle `reference`: a cycle-bound frame's CRC is
    /// checked with the high bits of [`cycle_of_tag`]`(its tag, reference)`, so a part of the
    /// current or the next cycle passes and one replayed 256·n cycles late fails
    /// (`crc_ok()` false). Other frames are checked as by [`FrameView::new`].
    pub fn in_cycle(raw: &'a RawFrame, reference: u32) -> Result<Self, DecodeError> {
        Self::checked(raw, Some(reference))
    }
    #[inline(always)]
    pub(super) fn checked(raw: &'a RawFrame, reference: Option<u32>) -> Result<Self, DecodeError> {
        let kind = FrameKind::from_id(raw.id()).ok_or(DecodeError::UnknownId)?;
        let def = kind.def();
        let d = raw.data();
        if d.len() != def.len as usize {
            return Err(DecodeError::WrongLength);
        }
        let crc_ok = d.split_first().is_some_and(|(c, rest)| {
            let cycle = match (reference, rest.first()) {
                (Some(r), Some(&tag)) => cycle_of_tag(tag, r),
                _ => 0,
            };
            *c == frame_crc(def, cycle, rest)
        });
        Ok(Self { def, raw, crc_ok })
    }
    /// Which frame.
    pub fn kind(&self) -> FrameKind {
        self.def.kind
    }
    /// The frame's definition.
    pub fn def(&self) -> &'static FrameDef {
        self.def
    }
    /// The alive counter (byte 1).
    pub fn counter(&self) -> u8 {
        self.raw.data()[1]
    }
    /// Whether the E2E CRC (byte 0) matches the data ID and the rest of the payload.
    pub fn crc_ok(&self) -> bool {
        self.crc_ok
    }
    /// Check the CRC, the reserved bits and every signal, and parse.
    pub fn decode(&self) -> Result<Decoded, DecodeError> {
        if !self.crc_ok() {
            return Err(DecodeError::BadCrc);
        }
        let data = self.raw.data();
        // One arm per frame with its definition known at compile time (see `Reader`); the two
        // joint-state frames and the two heartbeats share their tables (tested).
        let message = match self.def.kind {
            FrameKind::CycleStart => {
                let r = Reader::new(FrameKind::CycleStart.def(), CYCLE_START_SIGS, data)?;
                Message::CycleStart(CycleStart {
                    cycle: r.int(cycle_start::CYCLE)?,
                    sim_time_us: r.int(cycle_start::SIM_TIME_US)?,
                })
            }
            k @ (FrameKind::JointStateArm1 | FrameKind::JointStateArm2) => {
                let r = Reader::new(FrameKind::JointStateArm1.def(), JOINT_STATE_SIGS, data)?;
                Message::JointState(JointState {
                    arm: if k == FrameKind::JointStateArm1 {
                        Arm::Arm1
                    } else {
                        Arm::Arm2
                    },
                    q_rad: [r.phys(joint_state::Q1_RAD)?, r.phys(joint_state::Q2_RAD)?],
                    qd_rad_s: [
                        r.phys(joint_state::QD1_RAD_S)?,
                        r.phys(joint_state::QD2_RAD_S)?,
                    ],
                    qm_rad: [r.phys(joint_state::QM1_RAD)?, r.phys(joint_state::QM2_RAD)?],
                    qmd_rad_s: [
                        r.phys(joint_state::QMD1_RAD_S)?,
                        r.phys(joint_state::QMD2_RAD_S)?,
                    ],
                })
            }
            FrameKind::Forces => {
                let r = Reader::new(FrameKind::Forces.def(), FORCES_SIGS, data)?;
                Message::Forces(Forces {
                    fe_n: [
                        r.phys(forces::FE1X_N)?,
                        r.phys(forces::FE1Y_N)?,
                        r.phys(forces::FE2X_N)?,
                        r.phys(forces::FE2Y_N)?,
                    ],
                    lambda_n: r.phys(forces::LAMBDA_N)?,
                })
            }
            FrameKind::TorqueCmd => {
                let r = Reader::new(FrameKind::TorqueCmd.def(), TORQUE_CMD_SIGS, data)?;
                Message::TorqueCmd(TorqueCmd {
                    cycle: r.int(torque_cmd::CYCLE)?,
                    u_nm: [
                        r.phys(torque_cmd::U1_NM)?,
                        r.phys(torque_cmd::U2_NM)?,
                        r.phys(torque_cmd::U3_NM)?,
                        r.phys(torque_cmd::U4_NM)?,
                    ],
                })
            }
            FrameKind::Telemetry => {
                let r = Reader::new(FrameKind::Telemetry.def(), TELEMETRY_SIGS, data)?;
                Message::Telemetry(Telemetry {
                    e_m: r.phys(telemetry::E_M)?,
                    ed_m_s: r.phys(telemetry::ED_M_S)?,
                    e_lambda_n: r.phys(telemetry::E_LAMBDA_N)?,
                    e_fi_n: [
                        r.phys(telemetry::E_FI1_N)?,
                        r.phys(telemetry::E_FI2_N)?,
                        r.phys(telemetry::E_FI3_N)?,
                        r.phys(telemetry::E_FI4_N)?,
                    ],
                })
            }
            k @ (FrameKind::HeartbeatCtrl | FrameKind::HeartbeatHil) => {
                let r = Reader::new(FrameKind::HeartbeatCtrl.def(), HEARTBEAT_SIGS, data)?;
                Message::Heartbeat(Heartbeat {
                    sender: if k == FrameKind::HeartbeatCtrl {
                        Sender::Controller
                    } else {
                        Sender::Hil
                    },
                    state: state_from(r.code(heartbeat::STATE))?,
                    count: r.int(heartbeat::COUNT)?,
                })
            }
            FrameKind::Status => {
                let r = Reader::new(FrameKind::Status.def(), STATUS_SIGS, data)?;
                Message::Status(Status {
                    state: state_from(r.code(status::STATE))?,
                    fault: fault_from(r.code(status::FAULT_CODE))?,
                    compensation_on: r.flag(status::COMPENSATION_ON),
                    torque_limited: r.flag(status::TORQUE_LIMITED),
                    synced: r.flag(status::SYNCED),
                    gains: [
                        r.phys(status::GAIN_A0)?,
                        r.phys(status::GAIN_A1)?,
                        r.phys(status::GAIN_A2)?,
                    ],
                    last_reject: match r.code(status::LAST_REJECT) {
                        0 => None,
                        c => Some(RejectReason::from_code(c).ok_or(DecodeError::BadEnum)?),
                    },
                    reject_count: r.int(status::REJECT_COUNT)? as u16,
                    lost_count: r.int(status::LOST_COUNT)? as u16,
                    supervisor_trips: r.int(status::SUPERVISOR_TRIPS)? as u8,
                    step_cost: {
                        let na = u32::from(STEP_COST_NOT_AVAILABLE);
                        let (mean, max, over) = (
                            r.int(status::STEP_MEAN_CYCLES)?,
                            r.int(status::STEP_MAX_CYCLES)?,
                            r.int(status::STEPS_OVER_BUDGET)?,
                        );
                        if mean == na || max == na || over == na {
                            None
                        } else {
                            Some(StepCost {
                                mean_cycles: mean as u16,
                                max_cycles: max as u16,
                                over_budget: over as u16,
                            })
                        }
                    },
                })
            }
            FrameKind::Command => {
                let r = Reader::new(FrameKind::Command.def(), COMMAND_SIGS, data)?;
                Message::Command(Command {
                    command: CommandKind::from_code(r.code(command::COMMAND))
                        .ok_or(DecodeError::BadEnum)?,
                })
            }
            FrameKind::Fault => {
                let r = Reader::new(FrameKind::Fault.def(), FAULT_SIGS, data)?;
                Message::Fault(Fault {
                    code: fault_from(r.code(fault::FAULT_CODE))?,
                    cycle: r.int(fault::CYCLE)?,
                })
            }
            FrameKind::CommandAck => {
                let r = Reader::new(FrameKind::CommandAck.def(), COMMAND_ACK_SIGS, data)?;
                Message::CommandAck(CommandAck {
                    command: CommandKind::from_code(r.code(command_ack::COMMAND))
                        .ok_or(DecodeError::BadEnum)?,
                    command_counter: r.code(command_ack::COMMAND_COUNTER),
                    result: match r.code(command_ack::RESULT) {
                        0 => None,
                        c => Some(RejectReason::from_code(c).ok_or(DecodeError::BadEnum)?),
                    },
                    state: state_from(r.code(command_ack::STATE))?,
                })
            }
        };
        Ok(Decoded {
            message,
            counter: self.counter(),
        })
    }
}
