//! The frame table: identifiers, lengths, schedules, E2E data IDs and every signal's bits,
//! resolution and range (`DEFS`), a `const` the compiler checks.

use crate::codes::{CommandKind, FaultCode, NodeState, RejectReason};
use crate::signal::{
    counter_sig, crc_sig, phys, phys_full, reserved_bits, uint, Schedule, Sender, Signal,
};
use crate::StandardId;

/// Every frame of the protocol. The discriminant indexes [`DEFS`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameKind {
    /// Controller → HIL, event: a fault was latched.
    Fault = 0,
    /// HIL → controller, event: start / stop / fault reset / compensation on/off.
    Command = 1,
    /// HIL → controller, every cycle: cycle counter and simulation time.
    CycleStart = 2,
    /// HIL → controller, every cycle: joint state of arm 1.
    JointStateArm1 = 3,
    /// HIL → controller, every cycle: joint state of arm 2.
    JointStateArm2 = 4,
    /// HIL → controller, every cycle: wrist forces and contact force.
    Forces = 5,
    /// Controller → HIL, every cycle: the four motor torques for one cycle.
    TorqueCmd = 6,
    /// Controller → HIL, 10 Hz: controller heartbeat.
    HeartbeatCtrl = 7,
    /// HIL → controller, 10 Hz: HIL heartbeat.
    HeartbeatHil = 8,
    /// Controller → HIL, 10 Hz: state, fault, flags, adaptive gains, reject counters.
    Status = 9,
    /// Controller → HIL, every second cycle: tracking and force errors for plotting.
    Telemetry = 10,
    /// Controller → HIL, event: the answer to one `Command` frame (executed or why not).
    CommandAck = 11,
}

impl FrameKind {
    /// Every frame, in priority (identifier) order.
    pub const ALL: [FrameKind; 12] = [
        FrameKind::Fault,
        FrameKind::Command,
        FrameKind::CycleStart,
        FrameKind::JointStateArm1,
        FrameKind::JointStateArm2,
        FrameKind::Forces,
        FrameKind::TorqueCmd,
        FrameKind::HeartbeatCtrl,
        FrameKind::HeartbeatHil,
        FrameKind::Status,
        FrameKind::Telemetry,
        FrameKind::CommandAck,
    ];
    /// The frame's definition.
    #[inline(always)]
    pub fn def(self) -> &'static FrameDef {
        &DEFS[self as usize]
    }
    /// The frame with identifier `id`. One `match` on the table's identifiers (a compare
    /// tree, no scan of [`DEFS`]: every received frame asks, on the node and on the HIL).
    #[inline]
    pub fn from_id(id: StandardId) -> Option<FrameKind> {
        use FrameKind as K;
        const fn id_of(k: FrameKind) -> StandardId {
            DEFS[k as usize].id
        }
        const FAULT: StandardId = id_of(K::Fault);
        const COMMAND: StandardId = id_of(K::Command);
        const CYCLE_START: StandardId = id_of(K::CycleStart);
        const JOINT_STATE_ARM1: StandardId = id_of(K::JointStateArm1);
        const JOINT_STATE_ARM2: StandardId = id_of(K::JointStateArm2);
        const FORCES: StandardId = id_of(K::Forces);
        const TORQUE_CMD: StandardId = id_of(K::TorqueCmd);
        const HEARTBEAT_CTRL: StandardId = id_of(K::HeartbeatCtrl);
        const HEARTBEAT_HIL: StandardId = id_of(K::HeartbeatHil);
        const STATUS: StandardId = id_of(K::Status);
        const TELEMETRY: StandardId = id_of(K::Telemetry);
        const COMMAND_ACK: StandardId = id_of(K::CommandAck);
        match id {
            FAULT => Some(K::Fault),
            COMMAND => Some(K::Command),
            CYCLE_START => Some(K::CycleStart),
            JOINT_STATE_ARM1 => Some(K::JointStateArm1),
            JOINT_STATE_ARM2 => Some(K::JointStateArm2),
            FORCES => Some(K::Forces),
            TORQUE_CMD => Some(K::TorqueCmd),
            HEARTBEAT_CTRL => Some(K::HeartbeatCtrl),
            HEARTBEAT_HIL => Some(K::HeartbeatHil),
            STATUS => Some(K::Status),
            TELEMETRY => Some(K::Telemetry),
            COMMAND_ACK => Some(K::CommandAck),
            _ => None,
        }
    }
    /// The frame's identifier.
    pub fn id(self) -> StandardId {
        self.def().id
    }
    /// Whether the frame is bound to its cycle: a sensor part whose alive counter is the cycle
    /// tag `k mod 256` and whose payload does not carry the cycle (JointStateArm1,
    /// JointStateArm2, Forces). Its E2E CRC also covers bits 8..31 of `k`
    /// ([`crate::crc::e2e_crc_in_cycle`]). CycleStart and TorqueCmd carry the whole cycle in
    /// their payload, which the CRC covers anyway.
    pub const fn cycle_bound(self) -> bool {
        matches!(
            self,
            FrameKind::JointStateArm1 | FrameKind::JointStateArm2 | FrameKind::Forces
        )
    }
}

/// The cycle a cycle-bound frame with tag `tag` belongs to, seen from cycle `reference`: the
/// cycle `≡ tag (mod 256)` nearest to it, from `reference − 128` to `reference + 127`
/// (wrapping). With `reference` the receiver's current cycle k, a part of k or k + 1 gets its
/// own cycle, also where the tag wraps 255 → 0 and the high bits differ.
pub const fn cycle_of_tag(tag: u8, reference: u32) -> u32 {
    let d = tag.wrapping_sub(reference as u8) as i8;
    reference.wrapping_add(d as i32 as u32)
}

/// Length of one control cycle in µs.
pub const CYCLE_US: u32 = 1000;
/// Period of the low-rate frames (heartbeats, status) in cycles: 100 cycles = 10 Hz.
/// 10 Hz is the usual heartbeat rate of CANopen-style nodes and keeps them out of the 1 ms budget.
pub const LOW_RATE_PERIOD: u32 = 100;

/// One frame: identifier, length, E2E data ID, schedule and signal table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameDef {
    /// Which frame this is.
    pub kind: FrameKind,
    /// Frame name (also the DBC message name).
    pub name: &'static str,
    /// 11-bit identifier (lower = higher priority).
    pub id: StandardId,
    /// Payload length in bytes (a legal CAN FD length).
    pub len: u8,
    /// 16-bit E2E data ID that enters the CRC.
    pub data_id: u16,
    /// Transmitting node.
    pub sender: Sender,
    /// When it is sent.
    pub schedule: Schedule,
    /// Signals, `[0]` is the CRC and `[1]` the alive counter.
    pub signals: &'static [Signal],
    /// Per payload byte, the bits no signal covers (derived from `signals`).
    pub reserved: [u8; crate::MAX_DATA_LEN],
}

impl FrameDef {
    /// Bit mask of the bits of payload byte `byte` that no signal covers; they must be zero.
    pub fn reserved_mask(&self, byte: usize) -> u8 {
        self.reserved.get(byte).copied().unwrap_or(0xFF)
    }
}

/// Angles: 1 µrad per bit (requirement ≤ 1e-6 rad), 23 bits → ±4.194303 rad (covers ±π).
pub(super) const ANGLE_RES: f64 = 1e-6;
/// Angular velocities: 10 µrad/s per bit (requirement ≤ 1e-5 rad/s), 21 bits → ±10.48575 rad/s.
pub(super) const RATE_RES: f64 = 1e-5;
/// Forces: 1 mN per bit (requirement ≤ 1e-3 N), 21 bits, valid range ±1000 N.
pub(super) const FORCE_RES: f64 = 1e-3;
/// Force range ±1000 N (requirement: at least ±1000 N).
pub(super) const FORCE_MAX: f64 = 1000.0;
/// Torques: 1 mN·m per bit (requirement ≤ 1e-3 N·m), 20 bits, valid range ±500 N·m.
pub(super) const TORQUE_RES: f64 = 1e-3;
/// Torque range ±500 N·m (requirement: at least ±500 N·m).
pub(super) const TORQUE_MAX: f64 = 500.0;
/// Position error: 1 µm per bit (requirement ≤ 1e-6 m), 20 bits, range ±0.5 m
/// (the scenario starts 0.1 m off the trajectory).
pub(super) const POS_ERR_RES: f64 = 1e-6;
/// Velocity error: 10 µm/s per bit, 19 bits, range ±2.5 m/s (x1d moves at most 0.1 m/s).
pub(super) const VEL_ERR_RES: f64 = 1e-5;
/// Adaptive gains: 1e-4 per bit, 24 bits → ±838.8607 (the controller bounds them by projection).
pub(super) const GAIN_RES: f64 = 1e-4;

pub(super) const CYCLE_START_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("cycle", 16, 32, u32::MAX, ""),
    uint("sim_time_us", 48, 32, u32::MAX, "us"),
];

pub(super) const JOINT_STATE_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    phys_full("q1_rad", 16, 23, ANGLE_RES, "rad"),
    phys_full("q2_rad", 39, 23, ANGLE_RES, "rad"),
    phys_full("qd1_rad_s", 62, 21, RATE_RES, "rad/s"),
    phys_full("qd2_rad_s", 83, 21, RATE_RES, "rad/s"),
    phys_full("qm1_rad", 104, 23, ANGLE_RES, "rad"),
    phys_full("qm2_rad", 127, 23, ANGLE_RES, "rad"),
    phys_full("qmd1_rad_s", 150, 21, RATE_RES, "rad/s"),
    phys_full("qmd2_rad_s", 171, 21, RATE_RES, "rad/s"),
];

pub(super) const FORCES_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    phys("fe1x_n", 16, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe1y_n", 37, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe2x_n", 58, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe2y_n", 79, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("lambda_n", 100, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
];

pub(super) const TORQUE_CMD_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("cycle", 16, 32, u32::MAX, ""),
    phys("u1_nm", 48, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u2_nm", 68, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u3_nm", 88, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u4_nm", 108, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
];

pub(super) const TELEMETRY_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    phys("e_m", 16, 20, POS_ERR_RES, -0.5, 0.5, "m"),
    phys("ed_m_s", 36, 19, VEL_ERR_RES, -2.5, 2.5, "m/s"),
    phys("e_lambda_n", 55, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("e_fi1_n", 76, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("e_fi2_n", 97, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("e_fi3_n", 118, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("e_fi4_n", 139, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
];

pub(super) const HEARTBEAT_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("state", 16, 8, 3, ""),
    uint("count", 24, 32, u32::MAX, ""),
];

pub(super) const STATUS_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("state", 16, 8, 3, ""),
    uint("fault_code", 24, 8, FaultCode::MAX_CODE as u32, ""),
    uint("compensation_on", 32, 1, 1, ""),
    uint("torque_limited", 33, 1, 1, ""),
    uint("synced", 34, 1, 1, ""),
    phys_full("gain_a0", 40, 24, GAIN_RES, ""),
    phys_full("gain_a1", 64, 24, GAIN_RES, ""),
    phys_full("gain_a2", 88, 24, GAIN_RES, ""),
    uint("last_reject", 112, 8, RejectReason::MAX_CODE as u32, ""),
    uint("reject_count", 120, 16, 65535, ""),
    uint("lost_count", 136, 16, 65535, ""),
    uint("supervisor_trips", 152, 8, 255, ""),
    uint("step_mean_cycles", 160, 16, 65535, "cycles"),
    uint("step_max_cycles", 176, 16, 65535, "cycles"),
    uint("steps_over_budget", 192, 16, 65535, ""),
];

/// The raw value of the three step-cost signals of Status when the sender has no figure (a host
/// node, or a firmware image before its first report window): "not available".
pub const STEP_COST_NOT_AVAILABLE: u16 = u16::MAX;

/// The raw value that means "no value" (the DBC's `SNA`) of signal `s` of frame `kind`: the
/// invalid marker of a signed physical signal, [`STEP_COST_NOT_AVAILABLE`] for Status's step
/// cost, `None` for signals where every raw value is a value. The DBC and a decoder of a
/// recording take it from here.
pub fn sna_raw(kind: FrameKind, s: &Signal) -> Option<i64> {
    match (kind, s.name) {
        (FrameKind::Status, "step_mean_cycles" | "step_max_cycles" | "steps_over_budget") => {
            Some(i64::from(STEP_COST_NOT_AVAILABLE))
        }
        _ => s.invalid_marker(),
    }
}

pub(super) const COMMAND_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("command", 16, 8, 5, ""),
];

pub(super) const COMMAND_ACK_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("command", 16, 8, CommandKind::MAX_CODE as u32, ""),
    uint("command_counter", 24, 8, 255, ""),
    uint("result", 32, 8, RejectReason::MAX_CODE as u32, ""),
    uint("state", 40, 8, NodeState::MAX_CODE as u32, ""),
];

pub(super) const FAULT_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("fault_code", 16, 8, FaultCode::MAX_CODE as u32, ""),
    uint("cycle", 24, 32, u32::MAX, ""),
];

/// E2E data ID of a frame: `0xC000 | id`, so a payload that shows up under another
/// identifier fails its CRC.
pub(super) const fn data_id(id: u16) -> u16 {
    0xC000 | id
}

pub(super) const fn def(
    kind: FrameKind,
    name: &'static str,
    id: u16,
    len: u8,
    sender: Sender,
    schedule: Schedule,
    signals: &'static [Signal],
) -> FrameDef {
    // DEFS is a `const`: an identifier beyond 11 bits in the table stops the build here.
    let Some(std_id) = StandardId::new(id) else {
        panic!("frame table: identifier beyond 11 bits");
    };
    FrameDef {
        kind,
        name,
        id: std_id,
        len,
        data_id: data_id(id),
        sender,
        schedule,
        signals,
        reserved: reserved_bits(signals),
    }
}

/// The frame table, indexed by [`FrameKind`]. Being a `const`, it is checked by the compiler:
/// every identifier is built by [`StandardId::new`] in const context, so one beyond 11 bits
/// is a compile error, not a run-time one. Identifiers: fault highest, then commands,
/// then the cyclic control loop, then heartbeats/status, telemetry; the command
/// acknowledgement lowest (it reports; the command it answers already acted).
pub const DEFS: [FrameDef; 12] = [
    def(
        FrameKind::Fault,
        "Fault",
        0x010,
        8,
        Sender::Controller,
        Schedule::Event,
        FAULT_SIGS,
    ),
    def(
        FrameKind::Command,
        "Command",
        0x020,
        3,
        Sender::Hil,
        Schedule::Event,
        COMMAND_SIGS,
    ),
    def(
        FrameKind::CycleStart,
        "CycleStart",
        0x100,
        12,
        Sender::Hil,
        Schedule::EveryCycle,
        CYCLE_START_SIGS,
    ),
    def(
        FrameKind::JointStateArm1,
        "JointStateArm1",
        0x101,
        24,
        Sender::Hil,
        Schedule::EveryCycle,
        JOINT_STATE_SIGS,
    ),
    def(
        FrameKind::JointStateArm2,
        "JointStateArm2",
        0x102,
        24,
        Sender::Hil,
        Schedule::EveryCycle,
        JOINT_STATE_SIGS,
    ),
    def(
        FrameKind::Forces,
        "Forces",
        0x103,
        16,
        Sender::Hil,
        Schedule::EveryCycle,
        FORCES_SIGS,
    ),
    def(
        FrameKind::TorqueCmd,
        "TorqueCmd",
        0x110,
        16,
        Sender::Controller,
        Schedule::EveryCycle,
        TORQUE_CMD_SIGS,
    ),
    def(
        FrameKind::HeartbeatCtrl,
        "HeartbeatCtrl",
        0x140,
        8,
        Sender::Controller,
        Schedule::Slotted {
            period: LOW_RATE_PERIOD,
            offset: 3,
        },
        HEARTBEAT_SIGS,
    ),
    def(
        FrameKind::HeartbeatHil,
        "HeartbeatHil",
        0x141,
        8,
        Sender::Hil,
        Schedule::Slotted {
            period: LOW_RATE_PERIOD,
            offset: 1,
        },
        HEARTBEAT_SIGS,
    ),
    def(
        FrameKind::Status,
        "Status",
        0x150,
        32,
        Sender::Controller,
        Schedule::Slotted {
            period: LOW_RATE_PERIOD,
            offset: 5,
        },
        STATUS_SIGS,
    ),
    // Every second cycle (even k): with Telemetry every cycle the six cyclic frames alone
    // would take 45.6 % and no low-rate frame would fit under 50 % (see bus_load).
    def(
        FrameKind::Telemetry,
        "Telemetry",
        0x160,
        20,
        Sender::Controller,
        Schedule::Slotted {
            period: 2,
            offset: 0,
        },
        TELEMETRY_SIGS,
    ),
    // Below the control loop's frames, so an acknowledgement never delays a sensor set or a
    // torque command (bus_load::control_path_with_events counts only the events above them).
    def(
        FrameKind::CommandAck,
        "CommandAck",
        0x170,
        6,
        Sender::Controller,
        Schedule::Event,
        COMMAND_ACK_SIGS,
    ),
];
