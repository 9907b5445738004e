//! DBC text generated from the frame table (`can-protocol/protocol.dbc` is this output, kept in
//! the repository and checked against the table by `tests/dbc.rs`).
//!
//! Regenerate with `cargo run -p can-protocol --example gen_dbc > can-protocol/protocol.dbc`.

use core::fmt::{self, Write};

use crate::bus_load::{DATA_BPS, NOMINAL_BPS};
use crate::codes::{CommandKind, FaultCode, NodeState, RejectReason};
use crate::signal::{Schedule, Sender, Signal};
use crate::FrameDef;
use crate::{FrameKind, CYCLE_US, DEFS};

/// The database name (`DBName`), the bus name cantools shows.
pub const DB_NAME: &str = "HilCanFd";

fn node_long(s: Sender) -> &'static str {
    match s {
        Sender::Hil => "HIL (plant simulator)",
        Sender::Controller => "CTRL (controller node)",
    }
}

/// What a message is (its DBC comment, before sender and schedule).
pub fn message_comment(kind: FrameKind) -> &'static str {
    match kind {
        FrameKind::Fault => "A fault was latched: fault code and the last cycle seen; torque is zero from then on.",
        FrameKind::Command => "Command to the controller node: Start, Stop, FaultReset, CompensationOn/Off.",
        FrameKind::CycleStart => "Start of control cycle k: cycle counter and simulation time of the sample; first of the four sensor frames of the cycle.",
        FrameKind::JointStateArm1 => "Sensor frame: link and motor angles and rates of arm 1 (base at negative x).",
        FrameKind::JointStateArm2 => "Sensor frame: link and motor angles and rates of arm 2 (base at positive x).",
        FrameKind::Forces => "Sensor frame: wrist forces of both arms and the contact force on the constraint surface; completes the sensor set of the cycle.",
        FrameKind::TorqueCmd => "Motor torques answering the sensor set of cycle k (zero outside Running).",
        FrameKind::HeartbeatCtrl => "Heartbeat of the controller node: its state and a heartbeat count.",
        FrameKind::HeartbeatHil => "Heartbeat of the HIL: its state and a heartbeat count.",
        FrameKind::Status => "Controller status: state, latched fault, flags, adaptive gains, reject and loss counters.",
        FrameKind::Telemetry => "Tracking errors of the last control step: object position and velocity, contact force, internal forces.",
        FrameKind::CommandAck => "Answer to every Command frame with a good CRC: the command, the alive counter of the frame answered, the result and the state after it.",
    }
}

/// What a signal is (without unit and sender, which the comment adds), `None` when the table
/// has a signal this function does not know (the DBC test names it).
pub fn signal_what(kind: FrameKind, sig: &str) -> Option<&'static str> {
    use FrameKind as K;
    Some(match (kind, sig) {
        (K::JointStateArm1 | K::JointStateArm2 | K::Forces, "crc") => {
            "E2E CRC-8/SAE-J1850 over E2E_DataID (low, high), bits 8..31 of the cycle k (3 bytes, low first, not sent: E2E_CycleBound) and bytes 1.."
        }
        (_, "crc") => "E2E CRC-8/SAE-J1850 over E2E_DataID (low, high) and bytes 1..",
        (_, "alive_counter") => "E2E alive counter, +1 per frame (sensor frames: cycle k mod 256)",
        (K::Fault, "fault_code") => "Latched fault code",
        (K::Fault, "cycle") => "Last cycle counter the controller had seen",
        (K::Command, "command") => "Command code",
        (K::CycleStart, "cycle") => "Cycle counter k",
        (K::CycleStart, "sim_time_us") => "Simulation time of this sample",
        (K::JointStateArm1 | K::JointStateArm2, "q1_rad") => "Link angle of joint 1",
        (K::JointStateArm1 | K::JointStateArm2, "q2_rad") => "Link angle of joint 2",
        (K::JointStateArm1 | K::JointStateArm2, "qd1_rad_s") => "Link velocity of joint 1",
        (K::JointStateArm1 | K::JointStateArm2, "qd2_rad_s") => "Link velocity of joint 2",
        (K::JointStateArm1 | K::JointStateArm2, "qm1_rad") => {
            "Motor angle of joint 1 (transmission side of the backlash)"
        }
        (K::JointStateArm1 | K::JointStateArm2, "qm2_rad") => {
            "Motor angle of joint 2 (transmission side of the backlash)"
        }
        (K::JointStateArm1 | K::JointStateArm2, "qmd1_rad_s") => "Motor velocity of joint 1",
        (K::JointStateArm1 | K::JointStateArm2, "qmd2_rad_s") => "Motor velocity of joint 2",
        (K::Forces, "fe1x_n") => "Wrist force of arm 1 on the object, x",
        (K::Forces, "fe1y_n") => "Wrist force of arm 1 on the object, y",
        (K::Forces, "fe2x_n") => "Wrist force of arm 2 on the object, x",
        (K::Forces, "fe2y_n") => "Wrist force of arm 2 on the object, y",
        (K::Forces, "lambda_n") => "Contact force lambda along the constraint normal",
        (K::TorqueCmd, "cycle") => "Cycle counter of the sensor set this command answers",
        (K::TorqueCmd, "u1_nm") => "Motor torque, arm 1 joint 1",
        (K::TorqueCmd, "u2_nm") => "Motor torque, arm 1 joint 2",
        (K::TorqueCmd, "u3_nm") => "Motor torque, arm 2 joint 1",
        (K::TorqueCmd, "u4_nm") => "Motor torque, arm 2 joint 2",
        (K::HeartbeatCtrl | K::HeartbeatHil | K::Status, "state") => "Node state (CiA 402 style)",
        (K::HeartbeatCtrl | K::HeartbeatHil, "count") => "Heartbeats sent since start (wraps)",
        (K::Status, "fault_code") => "Latched fault (None outside Fault)",
        (K::Status, "compensation_on") => "Hysteresis compensation on",
        (K::Status, "torque_limited") => {
            "Torque saturation active in the last control step (a status, not a fault)"
        }
        (K::Status, "synced") => "Complete, valid sensor sets are arriving (watchdog satisfied)",
        (K::Status, "gain_a0") => "Adaptive gain a0 of the robust term",
        (K::Status, "gain_a1") => "Adaptive gain a1 of the robust term",
        (K::Status, "gain_a2") => "Adaptive gain a2 of the robust term",
        (K::Status, "last_reject") => "Reason of the most recent rejected frame",
        (K::Status, "reject_count") => "Rejected frames since start (saturating)",
        (K::Status, "lost_count") => {
            "Frames detected lost by the alive counters since start (saturating)"
        }
        (K::Status, "supervisor_trips") => {
            "Faults the loop supervisor latched since power-up (saturating)"
        }
        (K::Status, "step_mean_cycles") => {
            "Mean cycles of the control step over the last 1000-step window (65535: not available)"
        }
        (K::Status, "step_max_cycles") => {
            "Largest control step of the last 1000-step window, cycles (65535: not available)"
        }
        (K::Status, "steps_over_budget") => {
            "Steps of the last 1000-step window over the 20 us budget (65535: not available)"
        }
        (K::CommandAck, "command") => "The command answered",
        (K::CommandAck, "command_counter") => "Alive counter of the Command frame answered",
        (K::CommandAck, "result") => {
            "0: executed; otherwise the reject reason (a Stop is executed all the same)"
        }
        (K::CommandAck, "state") => "Controller state after the command",
        (K::Telemetry, "e_m") => "Object position error e = x1 - x1d along the constraint line",
        (K::Telemetry, "ed_m_s") => "Object velocity error de/dt",
        (K::Telemetry, "e_lambda_n") => "Contact-force error lambda - lambda_d",
        (K::Telemetry, "e_fi1_n") => "Internal-force error, arm 1 x",
        (K::Telemetry, "e_fi2_n") => "Internal-force error, arm 1 y",
        (K::Telemetry, "e_fi3_n") => "Internal-force error, arm 2 x",
        (K::Telemetry, "e_fi4_n") => "Internal-force error, arm 2 y",
        _ => return None,
    })
}

/// The DBC comment of one signal: what it is, its unit, its sender, and the SNA marker.
struct SignalComment<'a> {
    def: &'a FrameDef,
    sig: &'a Signal,
}

impl fmt::Display for SignalComment<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (d, s) = (self.def, self.sig);
        let what = signal_what(d.kind, s.name).unwrap_or("(no description)");
        write!(f, "{what}")?;
        if s.unit.is_empty() {
            write!(f, ", no unit")?;
        } else {
            write!(f, ", in {}", s.unit)?;
        }
        write!(f, ". Sent by {}.", node(d.sender))?;
        if let Some(raw) = s.invalid_marker() {
            write!(f, " Raw {raw} = SNA (no value).")?;
        }
        Ok(())
    }
}

fn node(s: Sender) -> &'static str {
    match s {
        Sender::Hil => "HIL",
        Sender::Controller => "CTRL",
    }
}

fn other(s: Sender) -> &'static str {
    match s {
        Sender::Hil => "CTRL",
        Sender::Controller => "HIL",
    }
}

/// Cycle time in ms for `GenMsgCycleTime` (0 for event frames).
fn cycle_ms(s: Schedule) -> u32 {
    s.period_cycles().map_or(0, |p| p * CYCLE_US / 1000)
}

fn value_table<W: Write, T: Copy + fmt::Debug>(
    w: &mut W,
    id: u16,
    sig: &str,
    zero: Option<&str>,
    all: &[T],
    code: impl Fn(T) -> u8,
) -> fmt::Result {
    write!(w, "VAL_ {id} {sig}")?;
    if let Some(z) = zero {
        write!(w, " 0 \"{z}\"")?;
    }
    for &v in all {
        write!(w, " {} \"{v:?}\"", code(v))?;
    }
    writeln!(w, " ;")
}

/// Write the DBC file for the whole frame table.
pub fn write_dbc<W: Write>(w: &mut W) -> fmt::Result {
    writeln!(w, "VERSION \"can-protocol {}\"", env!("CARGO_PKG_VERSION"))?;
    writeln!(w)?;
    writeln!(
        w,
        "NS_ :\n    CM_\n    BA_DEF_\n    BA_\n    VAL_\n    BA_DEF_DEF_\n"
    )?;
    writeln!(w, "BS_:\n")?;
    writeln!(w, "BU_: HIL CTRL\n")?;
    for d in &DEFS {
        writeln!(
            w,
            "BO_ {} {}: {} {}",
            d.id.as_raw(),
            d.name,
            d.len,
            node(d.sender)
        )?;
        for s in d.signals {
            writeln!(
                w,
                " SG_ {} : {}|{}@1{} ({},{}) [{}|{}] \"{}\" {}",
                s.name,
                s.start_bit,
                s.bits,
                if s.signed { '-' } else { '+' },
                s.factor,
                s.offset,
                s.min,
                s.max,
                s.unit,
                other(d.sender)
            )?;
        }
        writeln!(w)?;
    }
    writeln!(
        w,
        "CM_ \"CAN FD, 11-bit ids, BRS, {} kbit/s nominal / {} kbit/s data, cycle 1 ms. E2E: byte 0 = CRC-8/SAE-J1850 (0x1D, init 0xFF, xor 0xFF) over E2E_DataID (low, high) and bytes 1.., byte 1 = alive counter; in a message with E2E_CycleBound = 1 (a sensor part of cycle k, alive counter k mod 256) the CRC covers bits 8..31 of k (3 bytes, low first) between E2E_DataID and byte 1. A signed physical signal whose raw value is the most negative one (value description SNA) carries no value: the sender had NaN, the receiver rejects the frame. See docs/protocol.md.\";",
        NOMINAL_BPS / 1000,
        DATA_BPS / 1000
    )?;
    writeln!(
        w,
        "CM_ BU_ HIL \"HIL: plant simulator (two arms, object, constraint) and test harness.\";"
    )?;
    writeln!(
        w,
        "CM_ BU_ CTRL \"CTRL: controller node (SIL process, QEMU image or STM32G474 board).\";"
    )?;
    for d in &DEFS {
        write!(
            w,
            "CM_ BO_ {} \"{} Sent by {}, ",
            d.id.as_raw(),
            message_comment(d.kind),
            node_long(d.sender)
        )?;
        match d.schedule {
            Schedule::EveryCycle => write!(w, "every cycle (1 ms)")?,
            Schedule::Slotted { period, offset } => write!(
                w,
                "in cycles k with k mod {period} = {offset} (every {} ms)",
                period * CYCLE_US / 1000
            )?,
            Schedule::Event => write!(w, "on event")?,
        }
        writeln!(w, ".\";")?;
    }
    for d in &DEFS {
        for s in d.signals {
            writeln!(
                w,
                "CM_ SG_ {} {} \"{}\";",
                d.id.as_raw(),
                s.name,
                SignalComment { def: d, sig: s }
            )?;
        }
    }
    writeln!(w, "BA_DEF_ \"BusType\" STRING ;")?;
    writeln!(w, "BA_DEF_ \"DBName\" STRING ;")?;
    writeln!(w, "BA_DEF_ \"Baudrate\" INT 1000 1000000;")?;
    writeln!(w, "BA_DEF_ \"BaudrateCANFD\" INT 1000 16000000;")?;
    writeln!(w, "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";")?;
    writeln!(w, "BA_DEF_ BO_ \"CANFD_BRS\" ENUM \"0\",\"1\";")?;
    writeln!(
        w,
        "BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\";"
    )?;
    writeln!(w, "BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_ BO_ \"GenMsgSlotOffset\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_ BO_ \"E2E_DataID\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_ BO_ \"E2E_CycleBound\" INT 0 1;")?;
    writeln!(w, "BA_DEF_DEF_ \"BusType\" \"CAN FD\";")?;
    writeln!(w, "BA_DEF_DEF_ \"DBName\" \"\";")?;
    writeln!(w, "BA_DEF_DEF_ \"Baudrate\" {NOMINAL_BPS};")?;
    writeln!(w, "BA_DEF_DEF_ \"BaudrateCANFD\" {DATA_BPS};")?;
    writeln!(w, "BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN_FD\";")?;
    writeln!(w, "BA_DEF_DEF_ \"CANFD_BRS\" \"1\";")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgSendType\" \"Cyclic\";")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgCycleTime\" 0;")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgSlotOffset\" 0;")?;
    writeln!(w, "BA_DEF_DEF_ \"E2E_DataID\" 0;")?;
    writeln!(w, "BA_DEF_DEF_ \"E2E_CycleBound\" 0;")?;
    writeln!(w, "BA_ \"BusType\" \"CAN FD\";")?;
    writeln!(w, "BA_ \"DBName\" \"{DB_NAME}\";")?;
    writeln!(w, "BA_ \"Baudrate\" {NOMINAL_BPS};")?;
    writeln!(w, "BA_ \"BaudrateCANFD\" {DATA_BPS};")?;
    for d in &DEFS {
        writeln!(w, "BA_ \"VFrameFormat\" BO_ {} 14;", d.id.as_raw())?;
        writeln!(w, "BA_ \"CANFD_BRS\" BO_ {} 1;", d.id.as_raw())?;
        let event = d.schedule == Schedule::Event;
        writeln!(
            w,
            "BA_ \"GenMsgSendType\" BO_ {} {};",
            d.id.as_raw(),
            event as u8
        )?;
        writeln!(
            w,
            "BA_ \"GenMsgCycleTime\" BO_ {} {};",
            d.id.as_raw(),
            cycle_ms(d.schedule)
        )?;
        if let Schedule::Slotted { offset, .. } = d.schedule {
            writeln!(
                w,
                "BA_ \"GenMsgSlotOffset\" BO_ {} {};",
                d.id.as_raw(),
                offset
            )?;
        }
        writeln!(w, "BA_ \"E2E_DataID\" BO_ {} {};", d.id.as_raw(), d.data_id)?;
        if d.kind.cycle_bound() {
            writeln!(w, "BA_ \"E2E_CycleBound\" BO_ {} 1;", d.id.as_raw())?;
        }
    }
    for d in &DEFS {
        for s in d.signals {
            match s.name {
                "state" => value_table(
                    w,
                    d.id.as_raw(),
                    s.name,
                    None,
                    NodeState::ALL,
                    NodeState::code,
                )?,
                "fault_code" => value_table(
                    w,
                    d.id.as_raw(),
                    s.name,
                    None,
                    FaultCode::ALL,
                    FaultCode::code,
                )?,
                "command" => value_table(
                    w,
                    d.id.as_raw(),
                    s.name,
                    None,
                    CommandKind::ALL,
                    CommandKind::code,
                )?,
                "last_reject" => value_table(
                    w,
                    d.id.as_raw(),
                    s.name,
                    Some("None"),
                    RejectReason::ALL,
                    RejectReason::code,
                )?,
                _ => {}
            }
            if let Some(raw) = crate::frames::sna_raw(d.kind, s) {
                writeln!(w, "VAL_ {} {} {raw} \"SNA\" ;", d.id.as_raw(), s.name)?;
            }
        }
    }
    Ok(())
}
