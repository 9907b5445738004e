//! The frame set: one `const` signal table per frame, typed messages, encode and decode.
//!
//! Every frame starts with the E2E header: byte 0 = CRC-8 (see [`crate::crc`]) over the data ID
//! and bytes 1.., byte 1 = 8-bit alive counter. All signals are little-endian (Intel).

use crate::codes::{CommandKind, DecodeError, FaultCode, NodeState, RejectReason};
use crate::field::{
    command, command_ack, cycle_start, fault, forces, heartbeat, joint_state, status, telemetry,
    torque_cmd,
};
use crate::signal::{
    counter_sig, crc_sig, phys, phys_full, reserved_bits, uint, EncodeFlag, Schedule, Sender,
    Signal,
};
use crate::{RawFrame, StandardId};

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
const ANGLE_RES: f64 = 1e-6;
/// Angular velocities: 10 µrad/s per bit (requirement ≤ 1e-5 rad/s), 21 bits → ±10.48575 rad/s.
const RATE_RES: f64 = 1e-5;
/// Forces: 1 mN per bit (requirement ≤ 1e-3 N), 21 bits, valid range ±1000 N.
const FORCE_RES: f64 = 1e-3;
/// Force range ±1000 N (requirement: at least ±1000 N).
const FORCE_MAX: f64 = 1000.0;
/// Torques: 1 mN·m per bit (requirement ≤ 1e-3 N·m), 20 bits, valid range ±500 N·m.
const TORQUE_RES: f64 = 1e-3;
/// Torque range ±500 N·m (requirement: at least ±500 N·m).
const TORQUE_MAX: f64 = 500.0;
/// Position error: 1 µm per bit (requirement ≤ 1e-6 m), 20 bits, range ±0.5 m
/// (the scenario starts 0.1 m off the trajectory).
const POS_ERR_RES: f64 = 1e-6;
/// Velocity error: 10 µm/s per bit, 19 bits, range ±2.5 m/s (x1d moves at most 0.1 m/s).
const VEL_ERR_RES: f64 = 1e-5;
/// Adaptive gains: 1e-4 per bit, 24 bits → ±838.8607 (the controller bounds them by projection).
const GAIN_RES: f64 = 1e-4;

const CYCLE_START_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("cycle", 16, 32, u32::MAX, ""),
    uint("sim_time_us", 48, 32, u32::MAX, "us"),
];

const JOINT_STATE_SIGS: &[Signal] = &[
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

const FORCES_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    phys("fe1x_n", 16, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe1y_n", 37, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe2x_n", 58, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("fe2y_n", 79, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
    phys("lambda_n", 100, 21, FORCE_RES, -FORCE_MAX, FORCE_MAX, "N"),
];

const TORQUE_CMD_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("cycle", 16, 32, u32::MAX, ""),
    phys("u1_nm", 48, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u2_nm", 68, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u3_nm", 88, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
    phys("u4_nm", 108, 20, TORQUE_RES, -TORQUE_MAX, TORQUE_MAX, "N.m"),
];

const TELEMETRY_SIGS: &[Signal] = &[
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

const HEARTBEAT_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("state", 16, 8, 3, ""),
    uint("count", 24, 32, u32::MAX, ""),
];

const STATUS_SIGS: &[Signal] = &[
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

const COMMAND_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("command", 16, 8, 5, ""),
];

const COMMAND_ACK_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("command", 16, 8, CommandKind::MAX_CODE as u32, ""),
    uint("command_counter", 24, 8, 255, ""),
    uint("result", 32, 8, RejectReason::MAX_CODE as u32, ""),
    uint("state", 40, 8, NodeState::MAX_CODE as u32, ""),
];

const FAULT_SIGS: &[Signal] = &[
    crc_sig("crc"),
    counter_sig("alive_counter"),
    uint("fault_code", 16, 8, FaultCode::MAX_CODE as u32, ""),
    uint("cycle", 24, 32, u32::MAX, ""),
];

/// E2E data ID of a frame: `0xC000 | id`, so a payload that shows up under another
/// identifier fails its CRC.
const fn data_id(id: u16) -> u16 {
    0xC000 | id
}

const fn def(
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

/// Which arm a joint-state frame describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Arm {
    /// Arm 1 (base at negative x).
    Arm1,
    /// Arm 2 (base at positive x).
    Arm2,
}

/// Start of cycle `k` (HIL → controller).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CycleStart {
    /// Cycle counter k (the alive counters of this cycle's sensor frames are `k mod 256`).
    pub cycle: u32,
    /// Simulation time of the sample, µs.
    pub sim_time_us: u32,
}

/// Joint state of one arm (HIL → controller).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    /// Which arm.
    pub arm: Arm,
    /// Link angles q_i1, q_i2.
    pub q_rad: [f32; 2],
    /// Link velocities q̇_i1, q̇_i2.
    pub qd_rad_s: [f32; 2],
    /// Motor angles q_mi1, q_mi2.
    pub qm_rad: [f32; 2],
    /// Motor velocities q̇_mi1, q̇_mi2.
    pub qmd_rad_s: [f32; 2],
}

/// Wrist and contact forces (HIL → controller).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Forces {
    /// F_e1x, F_e1y, F_e2x, F_e2y.
    pub fe_n: [f32; 4],
    /// Contact force λ along the constraint normal.
    pub lambda_n: f32,
}

/// Motor torques answering cycle `cycle` (controller → HIL).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TorqueCmd {
    /// The cycle counter of the sensor set this command answers.
    pub cycle: u32,
    /// Motor torques u, joint order `[arm1 j1, arm1 j2, arm2 j1, arm2 j2]`.
    pub u_nm: [f32; 4],
}

/// Errors of one control step (controller → HIL).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Telemetry {
    /// Object position error e.
    pub e_m: f32,
    /// Object velocity error ė.
    pub ed_m_s: f32,
    /// Contact-force error e_λ.
    pub e_lambda_n: f32,
    /// Internal-force errors e_FI.
    pub e_fi_n: [f32; 4],
}

/// Heartbeat of either node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Heartbeat {
    /// Which node sends it (selects the identifier).
    pub sender: Sender,
    /// The sender's state.
    pub state: NodeState,
    /// Heartbeats sent since start (wraps).
    pub count: u32,
}

/// Controller status (controller → HIL).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Status {
    /// Drive state.
    pub state: NodeState,
    /// Latched fault (`None` outside `Fault`).
    pub fault: FaultCode,
    /// Hysteresis compensation on.
    pub compensation_on: bool,
    /// Torque saturation was active in the last control step (a status, not a fault).
    pub torque_limited: bool,
    /// Complete, valid sensor sets are arriving (watchdog satisfied).
    pub synced: bool,
    /// Adaptive gains â0, â1, â2.
    pub gains: [f32; 3],
    /// Reason of the most recent rejected frame.
    pub last_reject: Option<RejectReason>,
    /// Rejected frames since start (saturating).
    pub reject_count: u16,
    /// Frames detected lost by the alive counters since start (saturating).
    pub lost_count: u16,
    /// Faults the node's supervisor latched since power-up (divergence, contact lost, torque
    /// at its limit too long, model faults; saturating at 255). Fits the 8 bits that were
    /// spare in the 20-byte frame, so the frame length and the bus load are unchanged.
    pub supervisor_trips: u8,
    /// The firmware's measured control-step cost over its last report window; `None` (all
    /// three signals [`STEP_COST_NOT_AVAILABLE`]) when the sender measures none.
    pub step_cost: Option<StepCost>,
}

/// Cost of the control step (sensor frame in → TorqueCmd queued) over one report window of the
/// firmware (1000 steps), in its board counter's units: DWT cycles on the STM32G474,
/// instructions under QEMU `-icount` (counted as one cycle each). On the wire each field
/// saturates at 65 534, since 65 535 means "not available".
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StepCost {
    /// Mean cycles per step.
    pub mean_cycles: u16,
    /// Largest step.
    pub max_cycles: u16,
    /// Steps above the step budget (the firmware's `STEP_BUDGET_UNITS`, 20 µs at 170 MHz).
    pub over_budget: u16,
}

/// A command (HIL → controller).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Command {
    /// What to do.
    pub command: CommandKind,
}

/// The controller's answer to one `Command` frame with a good CRC and a known command
/// (controller → HIL): sent at once, whether the command was executed or not, so the sender
/// can wait for it and resend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CommandAck {
    /// The command answered.
    pub command: CommandKind,
    /// The alive counter of the `Command` frame answered.
    pub command_counter: u8,
    /// `None`: executed. Otherwise why not: `Repeated` or `WrongSequence` (its alive counter;
    /// a `Stop` is executed all the same) or `CommandRejected` (not allowed in this state).
    pub result: Option<RejectReason>,
    /// The controller's state after the command.
    pub state: NodeState,
}

/// A fault was latched (controller → HIL).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Fault {
    /// Which fault.
    pub code: FaultCode,
    /// The last cycle counter the controller had seen.
    pub cycle: u32,
}

/// Any protocol message, parsed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// See [`CycleStart`].
    CycleStart(CycleStart),
    /// See [`JointState`].
    JointState(JointState),
    /// See [`Forces`].
    Forces(Forces),
    /// See [`TorqueCmd`].
    TorqueCmd(TorqueCmd),
    /// See [`Telemetry`].
    Telemetry(Telemetry),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// See [`Status`].
    Status(Status),
    /// See [`Command`].
    Command(Command),
    /// See [`Fault`].
    Fault(Fault),
    /// See [`CommandAck`].
    CommandAck(CommandAck),
}

/// Which signals had to be saturated or were NaN during encoding (bit i = signal index i of
/// the frame's table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EncodeReport {
    /// Signals clamped to their range, as a bit mask: bit i set for signal i of the frame's
    /// table (`count_ones()` is how many).
    pub saturated: u32,
    /// Signals that were NaN (sent as the invalid marker; the receiver rejects the frame), as
    /// a bit mask like `saturated`.
    pub nan: u32,
}

impl EncodeReport {
    /// Every value was inside its range.
    pub fn is_clean(&self) -> bool {
        self.saturated == 0 && self.nan == 0
    }
}

/// An encoded frame and what encoding had to change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoded {
    /// The frame, ready for the bus.
    pub frame: RawFrame,
    /// Saturation / NaN flags.
    pub report: EncodeReport,
}

/// A decoded frame: its message and its alive counter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decoded {
    /// The parsed message.
    pub message: Message,
    /// The frame's alive counter.
    pub counter: u8,
}

/// Encoder state of one frame: writes straight into the frame it fills (no buffer of its own,
/// no copy). The signal table is passed to every call rather than kept in the struct: with the
/// definition known at compile time in each `match` arm and the codecs inlined, every bit
/// position, mask and range then folds into the code.
struct Writer<'f> {
    def: &'static FrameDef,
    /// The frame's whole data array; only `..def.len` is written (signals lie inside it, and a
    /// signal's 32-bit read-modify-write writes the bytes outside its mask back as read, i.e.
    /// zero beyond the length).
    data: &'f mut [u8; crate::MAX_DATA_LEN],
    report: EncodeReport,
}

/// The longest frame of the table (24 bytes): [`RawFrame::reset`] clears this many bytes with a
/// fixed-size store, and more only if the frame it reuses was longer.
const WRITER_LEN: usize = {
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
    fn new(def: &'static FrameDef, sigs: &'static [Signal], frame: &'f mut RawFrame) -> Self {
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
    fn flag(&mut self, idx: usize, f: EncodeFlag) {
        match f {
            EncodeFlag::Ok => {}
            EncodeFlag::Saturated => self.report.saturated |= 1 << idx,
            EncodeFlag::Nan => self.report.nan |= 1 << idx,
        }
    }
    /// Physical signal `idx` of `sigs` (the frame's table).
    #[inline(always)]
    fn phys(&mut self, sigs: &'static [Signal], idx: usize, x: f32) {
        let s = &sigs[idx];
        let (raw, f) = s.to_raw_f32(x);
        s.write_raw(self.data, raw);
        self.flag(idx, f);
    }
    /// Integer signal `idx` of `sigs`.
    #[inline(always)]
    fn int(&mut self, sigs: &'static [Signal], idx: usize, v: u32) {
        let s = &sigs[idx];
        let max = s.raw_max() as u32;
        if v > max {
            self.flag(idx, EncodeFlag::Saturated);
        }
        s.write_raw(self.data, v.min(max) as i64);
    }
    fn finish(self, counter: u8) -> EncodeReport {
        let len = self.def.len as usize;
        self.data[1] = counter;
        seal(self.def, &mut self.data[..len]);
        debug_assert!(self.data[len..].iter().all(|&b| b == 0));
        self.report
    }
}

/// Decoder of one frame's signals; like [`Writer`], built per `match` arm with a
/// compile-time definition.
struct Reader<'a> {
    sigs: &'static [Signal],
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    /// Checks the reserved bits of `data` against `def` (they must be zero) first; `sigs` is
    /// `def.signals`, named by its `const` so that it is a compile-time constant.
    #[inline(always)]
    fn new(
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
    fn phys(&self, idx: usize) -> Result<f32, DecodeError> {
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
    fn code(&self, idx: usize) -> u8 {
        self.sigs[idx].read_raw(self.data) as u8
    }
    #[inline(always)]
    fn int(&self, idx: usize) -> Result<u32, DecodeError> {
        let s = &self.sigs[idx];
        let raw = s.read_raw(self.data);
        if raw > s.raw_max() {
            return Err(DecodeError::OutOfRange);
        }
        Ok(raw as u32)
    }
    #[inline(always)]
    fn flag(&self, idx: usize) -> bool {
        self.sigs[idx].read_raw(self.data) == 1
    }
}

fn state_from(code: u8) -> Result<NodeState, DecodeError> {
    NodeState::from_code(code).ok_or(DecodeError::BadEnum)
}
fn fault_from(code: u8) -> Result<FaultCode, DecodeError> {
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
fn frame_crc(def: &FrameDef, cycle: u32, rest: &[u8]) -> u8 {
    if def.kind.cycle_bound() {
        bound_crc(def.data_id, cycle, rest)
    } else {
        crate::crc::e2e_crc(def.data_id, rest)
    }
}

#[inline(never)]
fn bound_crc(data_id: u16, cycle: u32, rest: &[u8]) -> u8 {
    crate::crc::e2e_crc_in_cycle(data_id, cycle, rest)
}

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
    fn checked(raw: &'a RawFrame, reference: Option<u32>) -> Result<Self, DecodeError> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raw::is_fd_len;
    use crate::signal::SignalKind;

    fn sample_messages() -> [Message; 12] {
        [
            Message::Fault(Fault {
                code: FaultCode::SensorTimeout,
                cycle: 123_456,
            }),
            Message::Command(Command {
                command: CommandKind::CompensationOff,
            }),
            Message::CycleStart(CycleStart {
                cycle: 0xDEAD_BEEF,
                sim_time_us: 42_000,
            }),
            Message::JointState(JointState {
                arm: Arm::Arm1,
                q_rad: [1.234567, -3.0],
                qd_rad_s: [0.5, -10.0],
                qm_rad: [1.3, -3.0],
                qmd_rad_s: [0.00001, 0.0],
            }),
            Message::JointState(JointState {
                arm: Arm::Arm2,
                q_rad: [-0.7, 2.2],
                qd_rad_s: [-0.25, 0.125],
                qm_rad: [-0.71, 2.21],
                qmd_rad_s: [1.0, -1.0],
            }),
            Message::Forces(Forces {
                fe_n: [10.001, -10.0, -999.999, 0.0],
                lambda_n: 9.876,
            }),
            Message::TorqueCmd(TorqueCmd {
                cycle: 77,
                u_nm: [1.5, -2.25, 499.999, -0.001],
            }),
            Message::Heartbeat(Heartbeat {
                sender: Sender::Controller,
                state: NodeState::Running,
                count: 9,
            }),
            Message::Heartbeat(Heartbeat {
                sender: Sender::Hil,
                state: NodeState::Ready,
                count: u32::MAX,
            }),
            Message::Status(Status {
                state: NodeState::Fault,
                fault: FaultCode::SensorTimeout,
                compensation_on: true,
                torque_limited: false,
                synced: true,
                gains: [0.5, 0.0123, -800.0],
                last_reject: Some(RejectReason::Repeated),
                reject_count: 65535,
                lost_count: 3,
                supervisor_trips: 7,
                step_cost: Some(StepCost {
                    mean_cycles: 4751,
                    max_cycles: 65534,
                    over_budget: 1000,
                }),
            }),
            Message::Telemetry(Telemetry {
                e_m: 0.000123,
                ed_m_s: -0.01,
                e_lambda_n: 0.4,
                e_fi_n: [1.0, -1.0, 999.0, -0.002],
            }),
            Message::CommandAck(CommandAck {
                command: CommandKind::Stop,
                command_counter: 200,
                result: Some(RejectReason::WrongSequence),
                state: NodeState::Ready,
            }),
        ]
    }

    #[test]
    fn status_step_cost_not_available_and_saturation() {
        let Some(&Message::Status(base)) = sample_messages()
            .iter()
            .find(|m| matches!(m, Message::Status(_)))
        else {
            panic!("no Status sample")
        };
        let round = |step_cost| {
            let m = Message::Status(Status { step_cost, ..base });
            let raw = m.encode(3).frame;
            let Ok(Decoded {
                message: Message::Status(s),
                ..
            }) = Message::decode(&raw)
            else {
                panic!("Status does not decode")
            };
            (raw, s.step_cost)
        };
        let (raw, back) = round(None);
        assert_eq!(back, None);
        assert_eq!(&raw.data()[20..26], &[0xFF; 6], "65 535 in all three");
        let top = StepCost {
            mean_cycles: u16::MAX,
            max_cycles: u16::MAX,
            over_budget: u16::MAX,
        };
        let (raw, back) = round(Some(top));
        let below = u16::MAX - 1;
        assert_eq!(
            back,
            Some(StepCost {
                mean_cycles: below,
                max_cycles: below,
                over_budget: below
            }),
            "a measured figure saturates below the marker"
        );
        assert_eq!(&raw.data()[20..22], &below.to_le_bytes());
        let cost = StepCost {
            mean_cycles: 0,
            max_cycles: 5145,
            over_budget: 3,
        };
        assert_eq!(round(Some(cost)).1, Some(cost));
    }

    #[test]
    fn frames_that_share_a_codec_share_their_tables() {
        // encode/decode use JointStateArm1's and HeartbeatCtrl's tables for their twins.
        for (a, b) in [
            (FrameKind::JointStateArm1, FrameKind::JointStateArm2),
            (FrameKind::HeartbeatCtrl, FrameKind::HeartbeatHil),
        ] {
            assert_eq!(a.def().signals, b.def().signals);
            assert_eq!(a.def().reserved, b.def().reserved);
            assert_eq!(a.def().len, b.def().len);
        }
    }

    #[test]
    fn from_id_finds_exactly_the_table_identifiers() {
        // Every 11-bit identifier: the match agrees with a scan of the table (a kind missing
        // from the match, or an identifier typed into it twice, fails here).
        for id in (0..=0x7FF).map(|raw| StandardId::new(raw).unwrap()) {
            let scan = DEFS.iter().find(|d| d.id == id).map(|d| d.kind);
            assert_eq!(FrameKind::from_id(id), scan, "id {id:#x}");
        }
    }

    #[test]
    fn table_is_consistent() {
        let mut ids = [StandardId::ZERO; 12];
        for (i, (d, k)) in DEFS.iter().zip(FrameKind::ALL).enumerate() {
            assert_eq!(d.kind, k, "DEFS is indexed by FrameKind");
            assert_eq!(k.def().kind, k);
            assert_eq!(FrameKind::from_id(d.id), Some(k));
            assert!(is_fd_len(d.len as usize), "{}", d.name);
            ids[i] = d.id;
            assert_eq!(d.signals[0].kind, SignalKind::Crc);
            assert_eq!((d.signals[0].start_bit, d.signals[0].bits), (0, 8));
            assert_eq!(d.signals[1].kind, SignalKind::AliveCounter);
            assert_eq!((d.signals[1].start_bit, d.signals[1].bits), (8, 8));
            let mut used = [false; 512];
            for s in d.signals {
                assert!(s.bits >= 1 && s.bits <= 32, "{}.{}", d.name, s.name);
                let end = s.start_bit as usize + s.bits as usize;
                assert!(
                    end <= d.len as usize * 8,
                    "{}.{} beyond the frame",
                    d.name,
                    s.name
                );
                for u in &mut used[s.start_bit as usize..end] {
                    assert!(!*u, "{}.{} overlaps", d.name, s.name);
                    *u = true;
                }
                let field = if s.signed {
                    (-(1i64 << (s.bits - 1)), (1i64 << (s.bits - 1)) - 1)
                } else {
                    (0, (1i64 << s.bits) - 1)
                };
                assert!(
                    s.raw_min() >= field.0 && s.raw_max() <= field.1,
                    "{}.{} range exceeds field",
                    d.name,
                    s.name
                );
                if let Some(m) = s.invalid_marker() {
                    assert!(m < s.raw_min(), "{}.{} marker inside range", d.name, s.name);
                }
            }
            for byte in 0..d.len as usize {
                let m = (0..8)
                    .filter(|b| !used[byte * 8 + b])
                    .fold(0u8, |m, b| m | 1 << b);
                assert_eq!(d.reserved_mask(byte), m, "{} byte {byte}", d.name);
            }
        }
        // Sorted by id = priority; the fault frame has the highest priority.
        assert!(ids.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(FrameKind::Fault.id(), ids[0]);
        let mut data_ids: [u16; 12] = core::array::from_fn(|i| DEFS[i].data_id);
        data_ids.sort_unstable();
        assert!(data_ids.windows(2).all(|w| w[0] != w[1]), "data IDs unique");
    }

    #[test]
    fn resolution_and_range_requirements() {
        // The resolution table of docs/protocol.md ("Frames"): angles ≤ 1e-6 rad, angular velocities ≤ 1e-5 rad/s,
        // forces ≤ 1e-3 N over ≥ ±1000 N, torques ≤ 1e-3 N·m over ≥ ±500 N·m, positions ≤ 1e-6 m.
        let mut seen = 0;
        for d in &DEFS {
            for s in d.signals {
                let (res, range) = match s.unit {
                    "rad" => (1e-6, core::f64::consts::PI),
                    "rad/s" => (1e-5, 0.0),
                    "N" => (1e-3, 1000.0),
                    "N.m" => (1e-3, 500.0),
                    "m" => (1e-6, 0.0),
                    _ => continue,
                };
                seen += 1;
                assert!(
                    s.factor <= res * (1.0 + 1e-12),
                    "{}.{} resolution {}",
                    d.name,
                    s.name,
                    s.factor
                );
                assert!(
                    s.max >= range && s.min <= -range,
                    "{}.{} range",
                    d.name,
                    s.name
                );
            }
        }
        assert!(seen > 30);
    }

    #[test]
    fn every_frame_round_trips() {
        for (i, m) in sample_messages().iter().enumerate() {
            let e = m.encode(i as u8 * 17);
            assert!(e.report.is_clean(), "{m:?}: {:?}", e.report);
            assert_eq!(e.frame.id(), m.kind().id());
            assert_eq!(e.frame.data().len(), m.kind().def().len as usize);
            let d = Message::decode(&e.frame).unwrap();
            assert_eq!(d.counter, i as u8 * 17);
            assert_eq!(d.message.kind(), m.kind());
            assert_close(m, &d.message);
        }
    }

    fn floats(m: &Message) -> flat::Floats {
        flat::floats(m)
    }

    /// Flattening helper for comparisons (test-only, no alloc needed).
    mod flat {
        use super::super::*;
        pub struct Floats(pub [f32; 10], pub usize, pub [f64; 10]);
        pub fn floats(m: &Message) -> Floats {
            let mut v = [0f32; 10];
            let mut r = [0f64; 10];
            let vals: &[(f32, f64)] = &match m {
                Message::JointState(j) => [
                    (j.q_rad[0], 1e-6),
                    (j.q_rad[1], 1e-6),
                    (j.qd_rad_s[0], 1e-5),
                    (j.qd_rad_s[1], 1e-5),
                    (j.qm_rad[0], 1e-6),
                    (j.qm_rad[1], 1e-6),
                    (j.qmd_rad_s[0], 1e-5),
                    (j.qmd_rad_s[1], 1e-5),
                    (0.0, 0.0),
                    (0.0, 0.0),
                ],
                Message::Forces(f) => {
                    let mut a = [(0.0, 0.0); 10];
                    for (i, x) in f.fe_n.iter().chain([f.lambda_n].iter()).enumerate() {
                        a[i] = (*x, 1e-3);
                    }
                    a
                }
                Message::TorqueCmd(t) => {
                    let mut a = [(0.0, 0.0); 10];
                    for (i, x) in t.u_nm.iter().enumerate() {
                        a[i] = (*x, 1e-3);
                    }
                    a[9] = (t.cycle as f32, 0.0);
                    a
                }
                Message::Telemetry(t) => {
                    let mut a = [(0.0, 0.0); 10];
                    a[0] = (t.e_m, 1e-6);
                    a[1] = (t.ed_m_s, 1e-5);
                    a[2] = (t.e_lambda_n, 1e-3);
                    for (i, x) in t.e_fi_n.iter().enumerate() {
                        a[3 + i] = (*x, 1e-3);
                    }
                    a
                }
                Message::Status(s) => {
                    let mut a = [(0.0, 0.0); 10];
                    for (i, x) in s.gains.iter().enumerate() {
                        a[i] = (*x, 1e-4);
                    }
                    a
                }
                _ => [(0.0, 0.0); 10],
            };
            for (i, (x, res)) in vals.iter().enumerate() {
                v[i] = *x;
                r[i] = *res;
            }
            Floats(v, vals.len(), r)
        }
    }

    fn assert_close(a: &Message, b: &Message) {
        let (fa, fb) = (floats(a), floats(b));
        for i in 0..fa.1 {
            let tol = fa.2[i] / 2.0 + (fa.0[i].abs() as f64) * 2f64.powi(-23);
            assert!(
                ((fa.0[i] - fb.0[i]) as f64).abs() <= tol,
                "signal {i}: {} vs {} (tol {tol})\n{a:?}\n{b:?}",
                fa.0[i],
                fb.0[i]
            );
        }
        // Non-float content must be identical.
        match (a, b) {
            (Message::Status(x), Message::Status(y)) => {
                assert_eq!(
                    (
                        x.state,
                        x.fault,
                        x.compensation_on,
                        x.torque_limited,
                        x.synced
                    ),
                    (
                        y.state,
                        y.fault,
                        y.compensation_on,
                        y.torque_limited,
                        y.synced
                    )
                );
                assert_eq!(
                    (
                        x.last_reject,
                        x.reject_count,
                        x.lost_count,
                        x.supervisor_trips
                    ),
                    (
                        y.last_reject,
                        y.reject_count,
                        y.lost_count,
                        y.supervisor_trips
                    )
                );
            }
            (Message::TorqueCmd(x), Message::TorqueCmd(y)) => assert_eq!(x.cycle, y.cycle),
            (Message::JointState(x), Message::JointState(y)) => assert_eq!(x.arm, y.arm),
            (Message::Telemetry(_), _) | (Message::Forces(_), _) => {}
            _ => assert_eq!(a, b),
        }
    }

    #[test]
    fn sensor_set_carries_the_cycle_tag() {
        let js = JointState {
            arm: Arm::Arm2,
            q_rad: [0.1, 0.2],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.1, 0.2],
            qmd_rad_s: [0.0; 2],
        };
        let set = encode_sensor_set(0x1_0203, 5, &[js, js], &Forces::default());
        let kinds = [
            FrameKind::CycleStart,
            FrameKind::JointStateArm1,
            FrameKind::JointStateArm2,
            FrameKind::Forces,
        ];
        for (e, k) in set.iter().zip(kinds) {
            let d = FrameView::in_cycle(&e.frame, 0x1_0203)
                .unwrap()
                .decode()
                .unwrap();
            assert_eq!(d.counter, 0x03);
            assert_eq!(d.message.kind(), k);
            // The parts are bound to their cycle: seen from 256 cycles later (same tag) or
            // as a frame of cycle 3 their CRC fails; CycleStart carries its cycle anyway.
            for other in [0x1_0303, 0x1_0103, 0x2_0203, 0x03] {
                let v = FrameView::in_cycle(&e.frame, other).unwrap();
                assert_eq!(v.crc_ok(), !k.cycle_bound(), "{k:?} from {other:#x}");
            }
            assert_eq!(FrameView::new(&e.frame).unwrap().crc_ok(), !k.cycle_bound());
        }
        // Seen from the cycle before (the part of the next cycle arrives early) it passes.
        assert!(FrameView::in_cycle(&set[3].frame, 0x1_0202)
            .unwrap()
            .crc_ok());
        // Below cycle 256 a part encoded alone equals the sensor set's.
        let small = encode_sensor_set(200, 5, &[js, js], &Forces::default());
        assert_eq!(
            small[3].frame,
            Message::Forces(Forces::default()).encode(200).frame
        );
        assert!(FrameView::new(&small[3].frame).unwrap().crc_ok());
    }

    /// The worked example of docs/protocol.md ("E2E protection"): Forces of cycle 0x0001_2345,
    /// every signal 0: CRC over 03 C1 | 23 01 00 | 45 00×14 = 0x07 (0x34 without the cycle).
    #[test]
    fn worked_example_of_the_cycle_binding() {
        let f = Message::Forces(Forces::default()).encode_in_cycle(0x0001_2345);
        let mut want = [0u8; 16];
        want[..2].copy_from_slice(&[0x07, 0x45]);
        assert_eq!(f.frame.data(), &want);
        assert_eq!(crate::crc::e2e_crc(0xC103, &want[1..]), 0x34);
    }

    #[test]
    fn cycle_of_tag_is_the_nearest_cycle_with_that_tag() {
        assert_eq!(cycle_of_tag(0x05, 0x305), 0x305);
        assert_eq!(cycle_of_tag(0x06, 0x305), 0x306);
        // The tag wraps 255 → 0 into the next 256 block.
        assert_eq!(cycle_of_tag(0x00, 0x2FF), 0x300);
        assert_eq!(cycle_of_tag(0xFF, 0x300), 0x2FF);
        assert_eq!(cycle_of_tag(0x85, 0x305), 0x285, "128 back");
        assert_eq!(cycle_of_tag(0x84, 0x305), 0x384, "127 on");
        assert_eq!(
            cycle_of_tag(0x00, u32::MAX),
            0,
            "wraps with the 32-bit cycle"
        );
        assert_eq!(cycle_of_tag(0xFF, 0), u32::MAX);
        for r in [0u32, 1, 255, 256, 0x1234_5678, u32::MAX] {
            for t in 0..=255u8 {
                let c = cycle_of_tag(t, r);
                assert_eq!(c as u8, t);
                assert!((c.wrapping_sub(r).wrapping_add(128)) < 256, "{r} {t}");
            }
        }
    }

    #[test]
    fn cycle_follower_checks_parts_in_the_cycle_of_the_last_cycle_start() {
        let js = JointState {
            arm: Arm::Arm1,
            q_rad: [0.1, 0.2],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.1, 0.2],
            qmd_rad_s: [0.0; 2],
        };
        let set = |k| encode_sensor_set(k, k * 1000, &[js, js], &Forces::default());
        let mut f = CycleFollower::new();
        for k in [0u32, 1, 254, 255, 256, 257, 70_000] {
            for e in set(k) {
                assert!(f.view(&e.frame).unwrap().crc_ok(), "cycle {k}");
            }
            assert_eq!(f.cycle(), Some(k));
        }
        // A part of cycle 70 000 − 256 does not pass in cycle 70 000.
        assert!(!f.view(&set(70_000 - 256)[1].frame).unwrap().crc_ok());
    }

    /// The word-wise reserved-bit check agrees with a byte-wise one for every bit of every frame.
    #[test]
    fn reserved_bits_word_check_equals_byte_check() {
        for def in DEFS.iter() {
            let n = def.len as usize;
            let byte_check =
                |d: &[u8]| d.iter().zip(def.reserved.iter()).any(|(&b, &m)| b & m != 0);
            for bit in 0..n * 8 {
                let mut d = [0u8; 64];
                d[bit / 8] = 1 << (bit % 8);
                let want = byte_check(&d[..n]);
                assert_eq!(
                    Reader::new(def, def.signals, &d[..n]).is_err(),
                    want,
                    "{} bit {bit}",
                    def.name
                );
            }
            let mut all = [0xFFu8; 64];
            assert_eq!(
                Reader::new(def, def.signals, &all[..n]).is_err(),
                byte_check(&all[..n])
            );
            all[..n]
                .iter_mut()
                .zip(def.reserved.iter())
                .for_each(|(b, m)| *b &= !m);
            assert!(
                Reader::new(def, def.signals, &all[..n]).is_ok(),
                "{}",
                def.name
            );
        }
        // Lengths that are not a multiple of 4 (the byte tail).
        let def = FrameKind::CycleStart.def();
        for n in 0..=def.len as usize {
            let d = [0xFFu8; 64];
            let want = d[..n]
                .iter()
                .zip(def.reserved.iter())
                .any(|(&b, &m)| b & m != 0);
            assert_eq!(
                Reader::new(def, def.signals, &d[..n]).is_err(),
                want,
                "len {n}"
            );
        }
    }

    #[test]
    fn encode_into_a_used_frame_equals_encode() {
        let msgs = [
            Message::TorqueCmd(TorqueCmd {
                cycle: 7,
                u_nm: [1.0, -2.0, 3.0, 1e9],
            }),
            Message::Forces(Forces {
                fe_n: [1.0, 2.0, 3.0, 4.0],
                lambda_n: 5.0,
            }),
            Message::Command(Command {
                command: CommandKind::Start,
            }),
        ];
        for m in msgs {
            for junk in [0usize, 8, 24, 64] {
                let mut f = RawFrame::new(StandardId::MAX, &[0xFF; 64][..junk]).unwrap();
                let r = m.encode_into(9, &mut f);
                let e = m.encode(9);
                assert_eq!((f, r), (e.frame, e.report), "{m:?} over {junk} bytes");
                // The derived PartialEq is only right if the bytes beyond the length are zero.
                assert_eq!(f, RawFrame::new(f.id(), f.data()).unwrap());
            }
        }
    }

    #[test]
    fn encode_saturates_and_flags_never_wraps() {
        let m = Message::Forces(Forces {
            fe_n: [2000.0, -1e9, f32::INFINITY, 5.0],
            lambda_n: f32::NAN,
        });
        let e = m.encode(0);
        assert_eq!(
            e.report.saturated,
            0b1110 << 1,
            "fe1x, fe1y, fe2x saturated"
        );
        assert_eq!(e.report.nan, 1 << 6, "lambda NaN");
        let mut ok = m;
        if let Message::Forces(f) = &mut ok {
            f.lambda_n = 1.0;
        }
        let d = Message::decode(&ok.encode(0).frame).unwrap();
        let Message::Forces(f) = d.message else {
            panic!("{d:?}")
        };
        assert_eq!(f.fe_n[0], 1000.0);
        assert_eq!(f.fe_n[1], -1000.0);
        assert_eq!(f.fe_n[2], 1000.0);
        // The NaN frame is rejected by the receiver.
        assert_eq!(Message::decode(&e.frame), Err(DecodeError::InvalidSignal));
        // Integer fields saturate too (Status counters are u16 on the Rust side, so use a
        // torque just past the range).
        let t = Message::TorqueCmd(TorqueCmd {
            cycle: 1,
            u_nm: [500.0006, -500.0006, 500.0004, 0.0],
        })
        .encode(0);
        assert_eq!(t.report.saturated, 0b11 << 3);
    }

    fn tamper(f: &RawFrame, edit: impl FnOnce(&mut [u8])) -> RawFrame {
        let mut d = [0u8; 64];
        let n = f.data().len();
        d[..n].copy_from_slice(f.data());
        edit(&mut d[..n]);
        let def = FrameKind::from_id(f.id()).unwrap().def();
        seal(def, &mut d[..n]);
        RawFrame::new(f.id(), &d[..n]).unwrap()
    }

    #[test]
    fn every_decode_error() {
        let msgs = sample_messages();
        let cs = msgs[2].encode(0).frame;
        assert_eq!(
            Message::decode(&RawFrame::new(StandardId::MAX, &[0; 8]).unwrap()),
            Err(DecodeError::UnknownId)
        );
        assert_eq!(
            Message::decode(&RawFrame::new(cs.id(), &cs.data()[..8]).unwrap()),
            Err(DecodeError::WrongLength)
        );
        let mut flipped = [0u8; 12];
        flipped.copy_from_slice(cs.data());
        flipped[7] ^= 4;
        assert_eq!(
            Message::decode(&RawFrame::new(cs.id(), &flipped).unwrap()),
            Err(DecodeError::BadCrc)
        );
        // Reserved bits 80..96 of CycleStart.
        assert_eq!(
            Message::decode(&tamper(&cs, |d| d[11] = 0x80)),
            Err(DecodeError::ReservedBits)
        );
        // Force raw value just past +1000 N with a good CRC.
        let forces = msgs[5].encode(0).frame;
        let sig = FrameKind::Forces.def().signals[crate::field::forces::FE1X_N];
        assert_eq!(
            Message::decode(&tamper(&forces, |d| sig.write_raw(d, 1_000_001))),
            Err(DecodeError::OutOfRange)
        );
        assert_eq!(
            Message::decode(&tamper(&forces, |d| sig.write_raw(d, -(1 << 20)))),
            Err(DecodeError::InvalidSignal)
        );
        let cmd = msgs[1].encode(0).frame;
        assert_eq!(
            Message::decode(&tamper(&cmd, |d| d[2] = 0)),
            Err(DecodeError::BadEnum)
        );
        assert_eq!(
            Message::decode(&tamper(&cmd, |d| d[2] = 6)),
            Err(DecodeError::BadEnum)
        );
        let status = msgs[9].encode(0).frame;
        assert_eq!(
            Message::decode(&tamper(&status, |d| d[2] = 4)),
            Err(DecodeError::BadEnum),
            "state"
        );
        assert_eq!(
            Message::decode(&tamper(&status, |d| d[3] = FaultCode::MAX_CODE + 1)),
            Err(DecodeError::BadEnum),
            "fault code"
        );
        assert_eq!(
            Message::decode(&tamper(&status, |d| d[14] = RejectReason::MAX_CODE + 1)),
            Err(DecodeError::BadEnum),
            "reject reason"
        );
        assert_eq!(
            Message::decode(&tamper(&status, |d| d[4] |= 0x08)),
            Err(DecodeError::ReservedBits)
        );
    }
}
