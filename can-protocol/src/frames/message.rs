//! The typed messages a frame carries, parsed.

use crate::codes::{CommandKind, FaultCode, NodeState, RejectReason};
use crate::signal::Sender;
use crate::RawFrame;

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
    /// three signals [`STEP_COST_NOT_AVAILABLE`](super::STEP_COST_NOT_AVAILABLE)) when the sender measures none.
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
