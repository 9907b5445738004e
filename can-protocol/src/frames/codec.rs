//! Encode and decode: a message into its frame (saturate and flag), a frame into its message
//! (checked), and the E2E seal of the sensor set.

use super::*;
use crate::codes::{DecodeError, FaultCode, NodeState};
use crate::field::{
    command, command_ack, cycle_start, fault, forces, heartbeat, joint_state, status, telemetry,
    torque_cmd,
};
use crate::signal::{EncodeFlag, Sender, Signal};
use crate::RawFrame;

/// Encoder state of one frame: writes straight into the frame it fills (no buffer of its own,
/// no copy). The signal table is passed to every call rather than kept in the struct: with the
/// definition known at compile time in each `match` arm and the codecs inlined, every bit
/// position, mask and range then folds into the code.
pub(super) struct Writer<'f> {
    def: &'static FrameDef,
    /// The frame's whole data array; only `..def.len` is written (signals lie inside it, and a
    /// signal's 32-bit read-modify-write writes the bytes outside its mask back as read, i.e.
    /// zero beyond the length).
    data: &'f mut [u8; crate::MAX_DATA_LEN],
    report: EncodeReport,
}

/// The longest frame of the table (computed from it below): [`RawFrame::reset`] clears this many bytes with a
/// fixed-size store, and more only if the frame it reuses was longer.
pub(super) const WRITER_LEN: usize = {
    let mut n = 0;
    let mut i = 0;
    while i < DEFS.len() {
        if DEFS[i].len as usize > n {
            n = DEFS[i].len as usize;
        }
        i += 1;
    }
    n
};

impl<'f> Writer<'f> {
    /// `sigs` must be `def.signals`, named by its `const` (checked in debug builds). `frame`
    /// becomes a `def` frame of zero bytes.
    #[inline(always)]
    pub(super) fn new(
        def: &'static FrameDef,
        sigs: &'static [Signal],
        frame: &'f mut RawFrame,
    ) -> Self {
        debug_assert!(def.signals == sigs);
        let data = frame
            .reset::<WRITER_LEN>(def.id, def.len as usize)
            .expect("frame table ids and lengths are legal (tested)");
        Self {
            def,
            data,
            report: EncodeReport::default(),
        }
    }
    #[inline(always)]
    pub(super) fn flag(&mut self, idx: usize, f: EncodeFlag) {
        match f {
            EncodeFlag::Ok => {}
            EncodeFlag::Saturated => self.report.saturated |= 1 << idx,
            EncodeFlag::Nan => self.report.nan |= 1 << idx,
        }
    }
    /// Physical signal `idx` of `sigs` (the frame's table).
    #[inline(always)]
    pub(super) fn phys(&mut self, sigs: &'static [Signal], idx: usize, x: f32) {
        let s = &sigs[idx];
        let (raw, f) = s.to_raw_f32(x);
        s.write_raw(self.data, raw);
        self.flag(idx, f);
    }
    /// Integer signal `idx` of `sigs`.
    #[inline(always)]
    pub(super) fn int(&mut self, sigs: &'static [Signal], idx: usize, v: u32) {
        let s = &sigs[idx];
        let max = s.raw_max() as u32;
        if v > max {
            self.flag(idx, EncodeFlag::Saturated);
        }
        s.write_raw(self.data, v.min(max) as i64);
    }
    pub(super) fn finish(self, counter: u8) -> EncodeReport {
        let len = self.def.len as usize;
        self.data[1] = counter;
        seal(self.def, &mut self.data[..len]);
        debug_assert!(self.data[len..].iter().all(|&b| b == 0));
        self.report
    }
}

/// Decoder of one frame's signals; like [`Writer`], built per `match` arm with a
/// compile-time definition.
pub(super) struct Reader<'a> {
    sigs: &'static [Signal],
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    /// Checks the reserved bits of `data` against `def` (they must be zero) first; `sigs` is
    /// `def.signals`, named by its `const` so that it is a compile-time constant.
    #[inline(always)]
    pub(super) fn new(
        def: &'static FrameDef,
        sigs: &'static [Signal],
        data: &'a [u8],
    ) -> Result<Self, DecodeError> {
        debug_assert!(def.signals == sigs);
        // Four bytes at a time (no early exit): about a quarter of a byte loop.
        let word = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let mut any = 0u32;
        let mut d = data.chunks_exact(4);
        for (b, m) in (&mut d).zip(def.reserved.chunks_exact(4)) {
            any |= word(b) & word(m);
        }
        let tail = data.len() & !3;
        for (&b, &m) in d
            .remainder()
            .iter()
            .zip(&def.reserved[tail.min(def.reserved.len())..])
        {
            any |= u32::from(b & m);
        }
        if any != 0 {
            return Err(DecodeError::ReservedBits);
        }
        Ok(Self { sigs, data })
    }
    #[inline(always)]
    pub(super) fn phys(&self, idx: usize) -> Result<f32, DecodeError> {
        let s = &self.sigs[idx];
        let raw = s.read_raw(self.data);
        if s.is_invalid(raw) {
            return Err(DecodeError::InvalidSignal);
        }
        if raw < s.raw_min() || raw > s.raw_max() {
            return Err(DecodeError::OutOfRange);
        }
        Ok(s.to_phys_f32(raw))
    }
    /// Raw unsigned value, no range check (enum codes are checked by their type).
    #[inline(always)]
    pub(super) fn code(&self, idx: usize) -> u8 {
        self.sigs[idx].read_raw(self.data) as u8
    }
    #[inline(always)]
    pub(super) fn int(&self, idx: usize) -> Result<u32, DecodeError> {
        let s = &self.sigs[idx];
        let raw = s.read_raw(self.data);
        if raw > s.raw_max() {
            return Err(DecodeError::OutOfRange);
        }
        Ok(raw as u32)
    }
    #[inline(always)]
    pub(super) fn flag(&self, idx: usize) -> bool {
        self.sigs[idx].read_raw(self.data) == 1
    }
}

pub(super) fn state_from(code: u8) -> Result<NodeState, DecodeError> {
    NodeState::from_code(code).ok_or(DecodeError::BadEnum)
}
pub(super) fn fault_from(code: u8) -> Result<FaultCode, DecodeError> {
    FaultCode::from_code(code).ok_or(DecodeError::BadEnum)
}

impl Message {
    /// The frame this message is sent in.
    pub fn kind(&self) -> FrameKind {
        match self {
            Message::CycleStart(_) => FrameKind::CycleStart,
            Message::JointState(j) => match j.arm {
                Arm::Arm1 => FrameKind::JointStateArm1,
                Arm::Arm2 => FrameKind::JointStateArm2,
            },
            Message::Forces(_) => FrameKind::Forces,
            Message::TorqueCmd(_) => FrameKind::TorqueCmd,
            Message::Telemetry(_) => FrameKind::Telemetry,
            Message::Heartbeat(h) => match h.sender {
                Sender::Controller => FrameKind::HeartbeatCtrl,
                Sender::Hil => FrameKind::HeartbeatHil,
            },
            Message::Status(_) => FrameKind::Status,
            Message::Command(_) => FrameKind::Command,
            Message::Fault(_) => FrameKind::Fault,
            Message::CommandAck(_) => FrameKind::CommandAck,
        }
    }

    /// Encode with alive counter `counter`: values outside a signal's range saturate and are
    /// flagged in the report, NaN is sent as the invalid marker and flagged.
    pub fn encode(&self, counter: u8) -> Encoded {
        let mut e = Encoded {
            frame: RawFrame::EMPTY,
            report: EncodeReport::default(),
        };
        e.report = self.encode_into(counter, &mut e.frame);
        e
    }

    /// [`Message::encode`] into `frame` (whatever it held before), in place: for transmit
    /// buffers that own their frame slots. Returns the encode report.
    pub fn encode_into(&self, counter: u8, frame: &mut RawFrame) -> EncodeReport {
        match self {
            Message::CycleStart(m) => {
                let sigs = CYCLE_START_SIGS;
                let mut w = Writer::new(FrameKind::CycleStart.def(), sigs, frame);
                w.int(sigs, cycle_start::CYCLE, m.cycle);
                w.int(sigs, cycle_start::SIM_TIME_US, m.sim_time_us);
                w.finish(counter)
            }
            Message::JointState(m) => {
                let sigs = JOINT_STATE_SIGS;
                let mut w = Writer::new(self.kind().def(), sigs, frame);
                // Unrolled: a constant index lets the signal's layout fold into the code.
                w.phys(sigs, joint_state::Q1_RAD, m.q_rad[0]);
                w.phys(sigs, joint_state::Q2_RAD, m.q_rad[1]);
                w.phys(sigs, joint_state::QD1_RAD_S, m.qd_rad_s[0]);
                w.phys(sigs, joint_state::QD2_RAD_S, m.qd_rad_s[1]);
                w.phys(sigs, joint_state::QM1_RAD, m.qm_rad[0]);
                w.phys(sigs, joint_state::QM2_RAD, m.qm_rad[1]);
                w.phys(sigs, joint_state::QMD1_RAD_S, m.qmd_rad_s[0]);
                w.phys(sigs, joint_state::QMD2_RAD_S, m.qmd_rad_s[1]);
                w.finish(counter)
            }
            Message::Forces(m) => {
                let sigs = FORCES_SIGS;
                let mut w = Writer::new(FrameKind::Forces.def(), sigs, frame);
                w.phys(sigs, forces::FE1X_N, m.fe_n[0]);
                w.phys(sigs, forces::FE1Y_N, m.fe_n[1]);
                w.phys(sigs, forces::FE2X_N, m.fe_n[2]);
                w.phys(sigs, forces::FE2Y_N, m.fe_n[3]);
                w.phys(sigs, forces::LAMBDA_N, m.lambda_n);
                w.finish(counter)
            }
            Message::TorqueCmd(m) => {
                let sigs = TORQUE_CMD_SIGS;
                let mut w = Writer::new(FrameKind::TorqueCmd.def(), sigs, frame);
                w.int(sigs, torque_cmd::CYCLE, m.cycle);
                w.phys(sigs, torque_cmd::U1_NM, m.u_nm[0]);
                w.phys(sigs, torque_cmd::U2_NM, m.u_nm[1]);
                w.phys(sigs, torque_cmd::U3_NM, m.u_nm[2]);
                w.phys(sigs, torque_cmd::U4_NM, m.u_nm[3]);
                w.finish(counter)
            }
            Message::Telemetry(m) => {
                let sigs = TELEMETRY_SIGS;
                let mut w = Writer::new(FrameKind::Telemetry.def(), sigs, frame);
                w.phys(sigs, telemetry::E_M, m.e_m);
                w.phys(sigs, telemetry::ED_M_S, m.ed_m_s);
                w.phys(sigs, telemetry::E_LAMBDA_N, m.e_lambda_n);
                w.phys(sigs, telemetry::E_FI1_N, m.e_fi_n[0]);
                w.phys(sigs, telemetry::E_FI2_N, m.e_fi_n[1]);
                w.phys(sigs, telemetry::E_FI3_N, m.e_fi_n[2]);
                w.phys(sigs, telemetry::E_FI4_N, m.e_fi_n[3]);
                w.finish(counter)
            }
            Message::Heartbeat(m) => {
                let sigs = HEARTBEAT_SIGS;
                let mut w = Writer::new(self.kind().def(), sigs, frame);
                w.int(sigs, heartbeat::STATE, m.state.code() as u32);
                w.int(sigs, heartbeat::COUNT, m.count);
                w.finish(counter)
            }
            Message::Status(m) => {
                let sigs = STATUS_SIGS;
                let mut w = Writer::new(FrameKind::Status.def(), sigs, frame);
                w.int(sigs, status::STATE, m.state.code() as u32);
                w.int(sigs, status::FAULT_CODE, m.fault.code() as u32);
                w.int(sigs, status::COMPENSATION_ON, m.compensation_on as u32);
                w.int(sigs, status::TORQUE_LIMITED, m.torque_limited as u32);
                w.int(sigs, status::SYNCED, m.synced as u32);
                w.phys(sigs, status::GAIN_A0, m.gains[0]);
                w.phys(sigs, status::GAIN_A1, m.gains[1]);
                w.phys(sigs, status::GAIN_A2, m.gains[2]);
                w.int(
                    sigs,
                    status::LAST_REJECT,
                    m.last_reject.map_or(0, |r| r.code() as u32),
                );
                w.int(sigs, status::REJECT_COUNT, m.reject_count as u32);
                w.int(sigs, status::LOST_COUNT, m.lost_count as u32);
                w.int(sigs, status::SUPERVISOR_TRIPS, m.supervisor_trips as u32);
                let na = u32::from(STEP_COST_NOT_AVAILABLE);
                let wire = |v: u16| u32::from(v).min(na - 1);
                let (mean, max, over) = m.step_cost.map_or((na, na, na), |c| {
                    (wire(c.mean_cycles), wire(c.max_cycles), wire(c.over_budget))
                });
                w.int(sigs, status::STEP_MEAN_CYCLES, mean);
                w.int(sigs, status::STEP_MAX_CYCLES, max);
                w.int(sigs, status::STEPS_OVER_BUDGET, over);
                w.finish(counter)
            }
            Message::Command(m) => {
                let sigs = COMMAND_SIGS;
                let mut w = Writer::new(FrameKind::Command.def(), sigs, frame);
                w.int(sigs, command::COMMAND, m.command.code() as u32);
                w.finish(counter)
            }
            Message::Fault(m) => {
                let sigs = FAULT_SIGS;
                let mut w = Writer::new(FrameKind::Fault.def(), sigs, frame);
                w.int(sigs, fault::FAULT_CODE, m.code.code() as u32);
                w.int(sigs, fault::CYCLE, m.cycle);
                w.finish(counter)
            }
            Message::CommandAck(m) => {
                let sigs = COMMAND_ACK_SIGS;
                let mut w = Writer::new(FrameKind::CommandAck.def(), sigs, frame);
                w.int(sigs, command_ack::COMMAND, m.command.code() as u32);
                w.int(sigs, command_ack::COMMAND_COUNTER, m.command_counter as u32);
                let result = m.result.map_or(0, |r| r.code() as u32);
                w.int(sigs, command_ack::RESULT, result);
                w.int(sigs, command_ack::STATE, m.state.code() as u32);
                w.finish(counter)
            }
        }
    }

    /// Encode as a frame of cycle `cycle` with its tag `cycle mod 256` as alive counter (the
    /// HIL's sensor frames): a cycle-bound frame ([`FrameKind::cycle_bound`]) is sealed with
    /// the cycle's high bits ([`seal_in_cycle`]); any other equals `encode(cycle as u8)`.
    pub fn encode_in_cycle(&self, cycle: u32) -> Encoded {
        let mut e = self.encode(cycle as u8);
        let kind = self.kind();
        if kind.cycle_bound() {
            let mut d = [0u8; crate::MAX_DATA_LEN];
            let n = e.frame.data().len();
            d[..n].copy_from_slice(e.frame.data());
            seal_in_cycle(kind.def(), &mut d[..n], cycle);
            e.frame = RawFrame::new(kind.id(), &d[..n]).expect("the frame's id and length");
        }
        e
    }

    /// Decode a raw frame: identifier, length, CRC, reserved bits and every signal are checked.
    /// A cycle-bound frame is checked as [`FrameView::new`] checks it (a cycle below 256).
    pub fn decode(raw: &RawFrame) -> Result<Decoded, DecodeError> {
        FrameView::new(raw)?.decode()
    }
}

/// The four sensor frames of cycle `cycle` as the HIL must send them: CycleStart,
/// JointStateArm1, JointStateArm2, Forces, each with alive counter `cycle mod 256` (the cycle
/// tag the controller pairs them by). `joints[i].arm` is overridden to match its slot.
pub fn encode_sensor_set(
    cycle: u32,
    sim_time_us: u32,
    joints: &[JointState; 2],
    forces: &Forces,
) -> [Encoded; 4] {
    let j = |i: usize, arm| Message::JointState(JointState { arm, ..joints[i] });
    [
        Message::CycleStart(CycleStart { cycle, sim_time_us }).encode_in_cycle(cycle),
        j(0, Arm::Arm1).encode_in_cycle(cycle),
        j(1, Arm::Arm2).encode_in_cycle(cycle),
        Message::Forces(*forces).encode_in_cycle(cycle),
    ]
}

/// Write the E2E CRC of `payload` (a frame of type `def`, alive counter already in byte 1)
/// into byte 0. Fault injection uses it to build frames with bad values but a good CRC.
/// A cycle-bound frame ([`FrameKind::cycle_bound`]) is sealed as a frame of a cycle below 256
/// (high bits 0), like [`Message::encode`]; [`seal_in_cycle`] seals it for any cycle.
/// Does nothing on an empty slice.
pub fn seal(def: &FrameDef, payload: &mut [u8]) {
    seal_in_cycle(def, payload, 0);
}

/// [`seal`] for a frame of cycle `cycle`: a cycle-bound frame's CRC covers bits 8..31 of
/// `cycle`; any other frame is sealed as by [`seal`].
#[inline]
pub fn seal_in_cycle(def: &FrameDef, payload: &mut [u8], cycle: u32) {
    if let Some((crc, rest)) = payload.split_first_mut() {
        *crc = frame_crc(def, cycle, rest);
    }
}

/// The E2E CRC of a `def` frame whose bytes 1.. are `rest`, as a frame of cycle `cycle` (used
/// only by cycle-bound frames). The bound case is out of line, so that the unbound frames'
/// CRC (the controller's own frames, encoded in its hot path) inlines as it did before there
/// was a bound case.
#[inline(always)]
pub(super) fn frame_crc(def: &FrameDef, cycle: u32, rest: &[u8]) -> u8 {
    if def.kind.cycle_bound() {
        bound_crc(def.data_id, cycle, rest)
    } else {
        crate::crc::e2e_crc(def.data_id, rest)
    }
}

#[inline(never)]
pub(super) fn bound_crc(data_id: u16, cycle: u32, rest: &[u8]) -> u8 {
    crate::crc::e2e_crc_in_cycle(data_id, cycle, rest)
}
