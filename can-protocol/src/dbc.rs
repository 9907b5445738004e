//! DBC text generated from the frame table (`can-protocol/protocol.dbc` is this output, kept in
//! the repository and checked against the table by `tests/dbc.rs`).
//!
//! Regenerate with `cargo run -p can-protocol --example gen_dbc > can-protocol/protocol.dbc`.

use core::fmt::{self, Write};

use crate::codes::{CommandKind, FaultCode, NodeState, RejectReason};
use crate::signal::{Schedule, Sender};
use crate::{CYCLE_US, DEFS};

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
        writeln!(w, "BO_ {} {}: {} {}", d.id, d.name, d.len, node(d.sender))?;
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
    writeln!(w, "CM_ \"CAN FD, 11-bit ids, BRS, 1 Mbit/s nominal / 5 Mbit/s data, cycle 1 ms. E2E: byte 0 = CRC-8/SAE-J1850 (0x1D, init 0xFF, xor 0xFF) over E2E_DataID (low, high) and bytes 1.., byte 1 = alive counter. See docs/protocol.md.\";")?;
    for d in &DEFS {
        let when = match d.schedule {
            Schedule::EveryCycle => "every cycle",
            Schedule::Slotted { .. } => "slotted (cycle k with k mod period = slot)",
            Schedule::Event => "on event",
        };
        writeln!(
            w,
            "CM_ BO_ {} \"{}, sent by {}\";",
            d.id,
            when,
            node(d.sender)
        )?;
    }
    writeln!(w, "BA_DEF_ \"BusType\" STRING ;")?;
    writeln!(w, "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";")?;
    writeln!(w, "BA_DEF_ BO_ \"CANFD_BRS\" ENUM \"0\",\"1\";")?;
    writeln!(
        w,
        "BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\";"
    )?;
    writeln!(w, "BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_ BO_ \"GenMsgSlotOffset\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_ BO_ \"E2E_DataID\" INT 0 65535;")?;
    writeln!(w, "BA_DEF_DEF_ \"BusType\" \"CAN FD\";")?;
    writeln!(w, "BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN_FD\";")?;
    writeln!(w, "BA_DEF_DEF_ \"CANFD_BRS\" \"1\";")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgSendType\" \"Cyclic\";")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgCycleTime\" 0;")?;
    writeln!(w, "BA_DEF_DEF_ \"GenMsgSlotOffset\" 0;")?;
    writeln!(w, "BA_DEF_DEF_ \"E2E_DataID\" 0;")?;
    writeln!(w, "BA_ \"BusType\" \"CAN FD\";")?;
    for d in &DEFS {
        writeln!(w, "BA_ \"VFrameFormat\" BO_ {} 14;", d.id)?;
        writeln!(w, "BA_ \"CANFD_BRS\" BO_ {} 1;", d.id)?;
        let event = d.schedule == Schedule::Event;
        writeln!(w, "BA_ \"GenMsgSendType\" BO_ {} {};", d.id, event as u8)?;
        writeln!(
            w,
            "BA_ \"GenMsgCycleTime\" BO_ {} {};",
            d.id,
            cycle_ms(d.schedule)
        )?;
        if let Schedule::Slotted { offset, .. } = d.schedule {
            writeln!(w, "BA_ \"GenMsgSlotOffset\" BO_ {} {};", d.id, offset)?;
        }
        writeln!(w, "BA_ \"E2E_DataID\" BO_ {} {};", d.id, d.data_id)?;
    }
    for d in &DEFS {
        for s in d.signals {
            match s.name {
                "state" => value_table(w, d.id, s.name, None, NodeState::ALL, NodeState::code)?,
                "fault_code" => {
                    value_table(w, d.id, s.name, None, FaultCode::ALL, FaultCode::code)?
                }
                "command" => {
                    value_table(w, d.id, s.name, None, CommandKind::ALL, CommandKind::code)?
                }
                "last_reject" => value_table(
                    w,
                    d.id,
                    s.name,
                    Some("None"),
                    RejectReason::ALL,
                    RejectReason::code,
                )?,
                "step_mean_cycles" | "step_max_cycles" | "steps_over_budget" => writeln!(
                    w,
                    "VAL_ {} {} {} \"SNA\" ;",
                    d.id,
                    s.name,
                    crate::STEP_COST_NOT_AVAILABLE
                )?,
                _ => {}
            }
        }
    }
    Ok(())
}
