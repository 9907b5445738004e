//! The drive state machine, in the spirit of CiA 402.
//!
//! ```text
//!            first complete sensor set            Start
//!   Init ─────────────────────────────▶ Ready ───────────▶ Running
//!    ▲                                   ▲  ◀─────────────    │
//!    │ FaultReset                        │       Stop         │
//!    │                                   │                    │
//!  Fault ◀──── watchdog / invalid output / firmware fault ────┘ (also from Ready)
//! ```
//!
//! Torque is commanded only in `Running`; every other state outputs zero (safe torque).
//! A fault is latched: only `FaultReset` leaves `Fault`, and it goes to `Init`, so the node
//! needs fresh sensor data before it is `Ready` again.

use can_protocol::{CommandKind, FaultCode, NodeState};

/// What the node must do after a command was accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    /// Nothing beyond the state change.
    None,
    /// Reset the control law before the first step (Ready → Running).
    ResetLaw,
    /// Forget E2E and sensor-set state (Fault → Init).
    Resync,
    /// Switch compensation.
    Compensation(bool),
}

/// State and latched fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateMachine {
    state: NodeState,
    fault: FaultCode,
}

impl Default for StateMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl StateMachine {
    /// Power-up: `Init`, no fault.
    pub const fn new() -> Self {
        Self {
            state: NodeState::Init,
            fault: FaultCode::None,
        }
    }
    /// Current state.
    pub fn state(&self) -> NodeState {
        self.state
    }
    /// Latched fault (`None` unless in `Fault`).
    pub fn fault(&self) -> FaultCode {
        self.fault
    }
    /// Whether torque may be commanded.
    pub fn torque_enabled(&self) -> bool {
        self.state == NodeState::Running
    }
    /// Whether the sensor watchdog is armed (sensor data has flowed and the node is not faulted).
    pub fn watchdog_armed(&self) -> bool {
        matches!(self.state, NodeState::Ready | NodeState::Running)
    }
    /// A complete, valid sensor set arrived.
    pub fn on_sensor_set(&mut self) {
        if self.state == NodeState::Init {
            self.state = NodeState::Ready;
        }
    }
    /// A command; `None` when it is not allowed in the current state (the node counts it as
    /// `CommandRejected`). Stop and FaultReset are idempotent where they have nothing to do.
    pub fn on_command(&mut self, c: CommandKind) -> Option<Effect> {
        match (c, self.state) {
            (CommandKind::Start, NodeState::Ready) => {
                self.state = NodeState::Running;
                Some(Effect::ResetLaw)
            }
            (CommandKind::Start, _) => None,
            (CommandKind::Stop, NodeState::Running) => {
                self.state = NodeState::Ready;
                Some(Effect::None)
            }
            (CommandKind::Stop, _) => Some(Effect::None),
            (CommandKind::FaultReset, NodeState::Fault) => {
                self.state = NodeState::Init;
                self.fault = FaultCode::None;
                Some(Effect::Resync)
            }
            (CommandKind::FaultReset, _) => Some(Effect::None),
            (CommandKind::CompensationOn, _) => Some(Effect::Compensation(true)),
            (CommandKind::CompensationOff, _) => Some(Effect::Compensation(false)),
        }
    }
    /// Latch `code`. Returns true when this is a new fault (the node then sends a Fault frame);
    /// a fault while already in `Fault` keeps the first code. `FaultCode::None` is ignored.
    pub fn on_fault(&mut self, code: FaultCode) -> bool {
        if code == FaultCode::None || self.state == NodeState::Fault {
            return false;
        }
        self.state = NodeState::Fault;
        self.fault = code;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cycle() {
        let mut s = StateMachine::new();
        assert_eq!(s.state(), NodeState::Init);
        assert_eq!(
            s.on_command(CommandKind::Start),
            None,
            "no start without data"
        );
        s.on_sensor_set();
        assert_eq!(s.state(), NodeState::Ready);
        assert!(!s.torque_enabled() && s.watchdog_armed());
        assert_eq!(s.on_command(CommandKind::Start), Some(Effect::ResetLaw));
        assert!(s.torque_enabled());
        assert_eq!(s.on_command(CommandKind::Start), None, "already running");
        assert_eq!(
            s.on_command(CommandKind::CompensationOff),
            Some(Effect::Compensation(false))
        );
        assert_eq!(s.state(), NodeState::Running);
        assert_eq!(s.on_command(CommandKind::Stop), Some(Effect::None));
        assert_eq!(s.state(), NodeState::Ready);
        assert_eq!(s.on_command(CommandKind::Stop), Some(Effect::None));
        assert_eq!(s.state(), NodeState::Ready);
    }

    #[test]
    fn fault_is_latched_until_reset() {
        let mut s = StateMachine::new();
        s.on_sensor_set();
        s.on_command(CommandKind::Start).unwrap();
        assert!(s.on_fault(FaultCode::SensorTimeout));
        assert_eq!(
            (s.state(), s.fault()),
            (NodeState::Fault, FaultCode::SensorTimeout)
        );
        assert!(!s.torque_enabled() && !s.watchdog_armed());
        assert!(!s.on_fault(FaultCode::BusOff), "first fault kept");
        assert_eq!(s.fault(), FaultCode::SensorTimeout);
        s.on_sensor_set();
        assert_eq!(s.state(), NodeState::Fault, "data does not clear a fault");
        assert_eq!(s.on_command(CommandKind::Start), None);
        assert_eq!(s.on_command(CommandKind::Stop), Some(Effect::None));
        assert_eq!(s.state(), NodeState::Fault);
        assert_eq!(s.on_command(CommandKind::FaultReset), Some(Effect::Resync));
        assert_eq!((s.state(), s.fault()), (NodeState::Init, FaultCode::None));
        assert!(!s.on_fault(FaultCode::None));
        assert_eq!(s.state(), NodeState::Init);
    }
}
