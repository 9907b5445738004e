//! The fault classes of the node: what detects each, where it is counted, what the node does
//! and how many cycles that takes. One table, rendered into docs/protocol.md ("Fault
//! classes"; `cargo run -p ctrl-node --example fault_table`), where a test checks that the
//! document holds exactly this rendering and that every reject reason and fault code has a row.
//! The latencies come from the configuration (watchdog window, supervisor times).

use can_protocol::{FaultCode, RejectReason};

use crate::{NodeConfig, Supervisor};

/// Where a class is counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Counted {
    /// `Counters::rejected(reason)`, Status `last_reject` / `reject_count`.
    Reject(RejectReason),
    /// A latched fault: Status `fault_code`, the Fault frame.
    Fault(FaultCode),
    /// A latched supervisor or model fault, also counted in `Counters::supervisor_trips`.
    Trip(FaultCode),
    /// Counted in the named counters, not rejected.
    Counters(&'static str),
}

/// How long from the cause to the reaction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Latency {
    /// In the call that receives the cause (the frame, the step): 0 cycles.
    Now,
    /// This many cycles.
    Cycles(u32),
    /// Up to this many cycles, plus the lockstep clock's silence grace when nothing arrives.
    WatchdogCycles(u32),
    /// Not the node's: the board reports it.
    Board,
}

/// One class of fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultClass {
    /// What goes wrong.
    pub class: &'static str,
    /// What sees it.
    pub detected_by: &'static str,
    /// Where it is counted.
    pub counted: Counted,
    /// What the node does.
    pub reaction: &'static str,
    /// From the cause to the reaction.
    pub latency: Latency,
}

const DROP: &str = "frame dropped, never reaches the law";

/// The fault classes of a node configured with `cfg`.
pub fn fault_classes(cfg: &NodeConfig) -> [FaultClass; 24] {
    use Counted::*;
    use Latency::*;
    let sup = Supervisor::new(cfg.supervisor, cfg.cycle_us);
    let timed = |c| Cycles(sup.cycles_for(c).unwrap_or(0));
    let row = |class, detected_by, counted, reaction, latency| FaultClass {
        class,
        detected_by,
        counted,
        reaction,
        latency,
    };
    let stop_timed = "torque 0 from the next cycle, Fault frame, latched until FaultReset";
    [
        row("identifier not in the protocol", "`FrameView::new`", Reject(RejectReason::UnknownId), DROP, Now),
        row("payload length not the frame's", "`FrameView::new`", Reject(RejectReason::WrongLength), DROP, Now),
        row("CRC wrong (corrupted, a payload under another id, or a sensor part replayed 256·n cycles late: its CRC covers its cycle)", "E2E checker", Reject(RejectReason::BadCrc), DROP, Now),
        row("NaN sent (invalid marker)", "decode", Reject(RejectReason::InvalidSignal), DROP, Now),
        row("raw value outside the signal's range", "decode", Reject(RejectReason::OutOfRange), DROP, Now),
        row("enumeration code undefined", "decode", Reject(RejectReason::BadEnum), DROP, Now),
        row("reserved bits set", "decode", Reject(RejectReason::ReservedBits), DROP, Now),
        row("duplicate (alive counter unchanged)", "E2E checker", Reject(RejectReason::Repeated), "dropped; a Stop is executed again; a Command is answered (CommandAck)", Now),
        row("stale, replayed or restarted stream (counter back or > 16 on)", "E2E checker", Reject(RejectReason::WrongSequence), "dropped, the checker resynchronises; a Stop is executed; a Command is answered", Now),
        row("sensor part of another cycle, or before any CycleStart (its cycle unknown); CycleStart not continuing the last (cycle 1..=16 on, time ≤ 1 cycle per cycle on)", "sensor-set assembly, node", Reject(RejectReason::CycleMismatch), "dropped; outside Running the break becomes the new reference, in Running it is never followed (nor takes the genuine one's alive counter)", Now),
        row("a frame the node sends itself, or none of its inputs", "node", Reject(RejectReason::UnexpectedFrame), DROP, Now),
        row("command not allowed in the state", "state machine", Reject(RejectReason::CommandRejected), "not executed, answered (CommandAck with the reason)", Now),
        row("sensor value at its range end (sender saturated, e.g. +inf), angle jump beyond the velocity range, frozen angles of a moving joint", "node plausibility", Reject(RejectReason::Implausible), "dropped; outside Running a jumped angle becomes the arm's reference, in Running it never does", Now),
        row("sensor frames lost", "E2E checker (`Lost(n)`), assembly", Counters("`lost_frames`, `incomplete_sets`"), "no control step and no TorqueCmd for that cycle", Now),
        row("no complete, valid sensor set (data stopped, all bad, clock silent)", "watchdog in `tick`", Fault(FaultCode::SensorTimeout), "torque 0 at once, Fault frame, latched until FaultReset", WatchdogCycles(cfg.watchdog_cycles + 1)),
        row("control law returned a non-finite torque", "node, before TorqueCmd", Fault(FaultCode::ControlOutputInvalid), "zero TorqueCmd for that cycle, Fault frame, latched", Now),
        row("CAN controller bus-off", "firmware (`Node::raise_fault`)", Fault(FaultCode::BusOff), "torque 0 at once, Fault frame, latched", Board),
        row("control step longer than `step_budget_us`", "`Node::end_step` (the caller measures)", Fault(FaultCode::CycleOverrun), "torque 0 at once (that step's TorqueCmd is out), Fault frame, latched", Now),
        row("tracking error beyond its bound", "loop supervisor", Trip(FaultCode::TrackingDiverged), stop_timed, timed(FaultCode::TrackingDiverged)),
        row("contact-force error beyond its bound", "loop supervisor", Trip(FaultCode::ContactForceDiverged), stop_timed, timed(FaultCode::ContactForceDiverged)),
        row("contact force below its safe minimum (lift-off)", "loop supervisor", Trip(FaultCode::ContactLost), stop_timed, timed(FaultCode::ContactLost)),
        row("motor torque at its limit", "loop supervisor", Trip(FaultCode::TorqueSaturated), stop_timed, timed(FaultCode::TorqueSaturated)),
        row("singular model term (an arm's Jacobian)", "the law's `model_fault`, node before TorqueCmd", Trip(FaultCode::ModelSingular), "zero TorqueCmd for that cycle, Fault frame, latched", Now),
        row("non-finite intermediate result", "the law's `model_fault`, node before TorqueCmd", Trip(FaultCode::ModelNonFinite), "zero TorqueCmd for that cycle, Fault frame, latched", Now),
    ]
}

/// The table as Markdown (what docs/protocol.md holds).
pub fn render(cfg: &NodeConfig, w: &mut impl core::fmt::Write) -> core::fmt::Result {
    writeln!(
        w,
        "| class | detected by | counter | reaction | latency, cycles |"
    )?;
    writeln!(w, "|---|---|---|---|---|")?;
    for c in fault_classes(cfg) {
        write!(w, "| {} | {} | ", c.class, c.detected_by)?;
        match c.counted {
            Counted::Reject(r) => write!(w, "rejected `{r:?}` ({})", r.code())?,
            Counted::Fault(f) => write!(w, "fault `{f:?}` ({})", f.code())?,
            Counted::Trip(f) => write!(w, "fault `{f:?}` ({}), `supervisor_trips`", f.code())?,
            Counted::Counters(s) => write!(w, "{s}")?,
        }
        write!(w, " | {} | ", c.reaction)?;
        match c.latency {
            Latency::Now => write!(w, "0")?,
            Latency::Cycles(n) => write!(w, "{n}")?,
            Latency::WatchdogCycles(n) => write!(w, "≤ {n} (lockstep clock, nothing arriving: + its silence grace, 0.5 s in the host and the QEMU image)")?,
            Latency::Board => write!(w, "the board's")?,
        }
        writeln!(w, " |")?;
    }
    Ok(())
}
