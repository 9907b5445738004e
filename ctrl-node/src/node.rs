//! The controller node: frames in, frames out, one control step per complete sensor set.
//!
//! Two entry points, both non-blocking and panic-free on any input:
//! - [`Node::on_frame`] for every received frame (from the FDCAN RX interrupt/FIFO, a SocketCAN
//!   socket or an in-process bus). A complete, valid sensor set of cycle k runs the control
//!   step at once and sends `TorqueCmd(k)` (and the frames due in cycle k).
//!   It is the two halves [`Node::receive`] (time-critical: frame in → `TorqueCmd` queued) and
//!   [`Node::send_deferred`] (the other frames due in cycle k: Telemetry, Heartbeat, Status),
//!   which a firmware may call separately, torque first and housekeeping after, as drive
//!   firmware does. The frames and their order on the bus are the same either way: any node
//!   call first sends what is still deferred.
//! - [`Node::tick`] with a monotonic time in µs, at least once per cycle (the firmware's 1 kHz
//!   timer or main loop; the host's `Instant`; simulated time in lockstep tests). It runs the
//!   sensor watchdog and the timed heartbeat/status when no sensor data flows.
//!
//! The time of a sensor set is the time of the last tick before it, so the watchdog can only
//! trip early, never late, by up to one tick period.

use can_protocol::{
    CommandKind, E2eChecker, E2eStatus, Fault, FaultCode, FrameKind, FrameView, Heartbeat, Message,
    NodeState, RawFrame, RejectReason, Sender, Status, Telemetry, TorqueCmd, TxCounter, CYCLE_US,
    LOW_RATE_PERIOD,
};
use ctrl_core::{ControlOutput, Controller, ControllerConfig, Measurement, ModelFault};

use crate::assembler::{Assembler, Offer, Part};
use crate::law::ControlLaw;
use crate::sink::FrameSink;
use crate::state::{Effect, StateMachine};
use crate::supervisor::{Sample, Supervisor, SupervisorConfig};

/// Default watchdog: 5 cycles (5 ms) without a complete, valid sensor set. Long enough to ride
/// out a few lost or late frames of a non-real-time host in the loop, short compared with the
/// arm's slowest dynamics (motor-side mode √(K_m/J_m) = √(100/5) ≈ 4.5 rad/s, period ≈ 1.4 s),
/// so the stale torque is held for well under 1 % of that period.
pub const DEFAULT_WATCHDOG_CYCLES: u32 = 5;

/// Node configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig {
    /// Watchdog: this many cycles without a complete, valid sensor set → `SensorTimeout` fault.
    pub watchdog_cycles: u32,
    /// Cycle length, µs (the protocol's 1 ms).
    pub cycle_us: u32,
    /// Largest alive-counter advance accepted as `Lost(n)` by the receive checkers.
    pub max_delta: u8,
    /// Bounds and times of the loop supervisor ([`crate::supervisor`]).
    pub supervisor: SupervisorConfig,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            watchdog_cycles: DEFAULT_WATCHDOG_CYCLES,
            cycle_us: CYCLE_US,
            max_delta: can_protocol::e2e::DEFAULT_MAX_DELTA,
            supervisor: SupervisorConfig::default(),
        }
    }
}

/// Number of reject-reason slots (index = wire code; slot 0 unused).
pub const REJECT_SLOTS: usize = 13;

/// What the node has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    rejected: [u32; REJECT_SLOTS],
    /// Reason of the most recent rejected frame.
    pub last_reject: Option<RejectReason>,
    /// Frames the alive counters say were lost (sum of `Lost(n)`).
    pub lost_frames: u32,
    /// Cycles whose `CycleStart` came but whose set never completed.
    pub incomplete_sets: u32,
    /// Complete, valid sensor sets.
    pub sensor_sets: u32,
    /// Calls of the control law.
    pub control_steps: u32,
    /// Accepted commands.
    pub commands: u32,
    /// Faults latched by the loop supervisor and the law's model checks since power-up
    /// (`TrackingDiverged` … `ModelNonFinite`; Status carries it saturated to 255).
    pub supervisor_trips: u32,
}

impl Counters {
    /// Frames rejected for `reason`.
    pub fn rejected(&self, reason: RejectReason) -> u32 {
        self.rejected[reason.code() as usize]
    }
    /// All rejected frames.
    pub fn rejected_total(&self) -> u32 {
        self.rejected.iter().fold(0u32, |a, &b| a.saturating_add(b))
    }
    fn count(&mut self, reason: RejectReason) {
        let slot = &mut self.rejected[reason.code() as usize];
        *slot = slot.saturating_add(1);
        self.last_reject = Some(reason);
    }
}

/// Receive-side E2E checkers, one per frame the node accepts.
#[derive(Clone, Copy, Debug)]
struct Rx {
    cycle_start: E2eChecker,
    joints: [E2eChecker; 2],
    forces: E2eChecker,
    heartbeat: E2eChecker,
    command: E2eChecker,
}

impl Rx {
    fn new(max_delta: u8) -> Self {
        let c = |k| E2eChecker::with_max_delta(k, max_delta);
        Self {
            cycle_start: c(FrameKind::CycleStart),
            joints: [c(FrameKind::JointStateArm1), c(FrameKind::JointStateArm2)],
            forces: c(FrameKind::Forces),
            heartbeat: c(FrameKind::HeartbeatHil),
            command: c(FrameKind::Command),
        }
    }
    fn get(&mut self, k: FrameKind) -> Option<&mut E2eChecker> {
        match k {
            FrameKind::CycleStart => Some(&mut self.cycle_start),
            FrameKind::JointStateArm1 => Some(&mut self.joints[0]),
            FrameKind::JointStateArm2 => Some(&mut self.joints[1]),
            FrameKind::Forces => Some(&mut self.forces),
            FrameKind::HeartbeatHil => Some(&mut self.heartbeat),
            FrameKind::Command => Some(&mut self.command),
            _ => None,
        }
    }
    /// Forget sensor-frame sequence state (after a fault reset). Commands keep their checker
    /// so that a duplicated FaultReset is still recognised as a repeat.
    fn resync(&mut self) {
        self.cycle_start.reset();
        self.joints.iter_mut().for_each(E2eChecker::reset);
        self.forces.reset();
        self.heartbeat.reset();
    }
}

/// Alive counters of the frames the node sends.
#[derive(Clone, Copy, Debug, Default)]
struct Tx {
    torque: TxCounter,
    telemetry: TxCounter,
    heartbeat: TxCounter,
    status: TxCounter,
    fault: TxCounter,
}

/// The controller node. Generic over the control law so tests can watch it; the firmware and
/// the SIL controller use [`ctrl_core::Controller`].
#[derive(Clone, Debug)]
pub struct Node<L: ControlLaw = Controller> {
    cfg: NodeConfig,
    law: L,
    sm: StateMachine,
    asm: Assembler,
    rx: Rx,
    tx: Tx,
    counters: Counters,
    now_us: u64,
    last_set_us: Option<u64>,
    last_cycle: u32,
    next_timed_low_rate_us: u64,
    torque_nm: [f32; 4],
    torque_limited: bool,
    /// Two output slots: the law writes into `outputs[1 - out_slot]`, which becomes the last
    /// output (the slot index flips) only if it is valid, so an invalid output never replaces
    /// the last used one and no 108-byte output is copied per step.
    outputs: [ControlOutput; 2],
    /// Index of the last used output; meaningful once `has_output`.
    out_slot: usize,
    has_output: bool,
    last_measurement: Option<Measurement>,
    heartbeats: u32,
    hil_state: Option<NodeState>,
    deferred: Option<Deferred>,
    supervisor: Supervisor,
}

/// The frames of a completed sensor set that follow its `TorqueCmd`.
#[derive(Clone, Copy, Debug)]
struct Deferred {
    /// The set's cycle (selects the slotted frames due).
    cycle: u32,
    /// The law ran and its output was used: Telemetry from `last_output` (if due).
    telemetry: bool,
}

impl Node<Controller> {
    /// A node running `ctrl_core::Controller::new(controller)`.
    pub fn with_controller(cfg: NodeConfig, controller: ControllerConfig) -> Self {
        Self::new(cfg, Controller::new(controller))
    }
}

impl<L: ControlLaw> Node<L> {
    /// A node in `Init` driving `law`.
    pub fn new(cfg: NodeConfig, law: L) -> Self {
        Self {
            cfg,
            law,
            sm: StateMachine::new(),
            asm: Assembler::new(),
            rx: Rx::new(cfg.max_delta),
            tx: Tx::default(),
            counters: Counters::default(),
            now_us: 0,
            last_set_us: None,
            last_cycle: 0,
            next_timed_low_rate_us: 0,
            torque_nm: [0.0; 4],
            torque_limited: false,
            outputs: [ControlOutput::default(); 2],
            out_slot: 0,
            has_output: false,
            last_measurement: None,
            heartbeats: 0,
            hil_state: None,
            deferred: None,
            supervisor: Supervisor::new(cfg.supervisor, cfg.cycle_us),
        }
    }

    /// Drive state.
    pub fn state(&self) -> NodeState {
        self.sm.state()
    }
    /// Latched fault (`FaultCode::None` unless in `Fault`).
    pub fn fault(&self) -> FaultCode {
        self.sm.fault()
    }
    /// The motor torques in force now: the last command in `Running`, zero in every other state.
    /// The firmware applies these to the drives.
    pub fn torque_nm(&self) -> [f32; 4] {
        self.torque_nm
    }
    /// Counters of received, rejected and processed frames.
    pub fn counters(&self) -> Counters {
        Counters {
            incomplete_sets: self.asm.incomplete_sets(),
            ..self.counters
        }
    }
    /// The last control-law output that was used.
    pub fn last_output(&self) -> Option<&ControlOutput> {
        self.has_output.then(|| &self.outputs[self.out_slot])
    }
    /// The last measurement handed to the control law.
    pub fn last_measurement(&self) -> Option<&Measurement> {
        self.last_measurement.as_ref()
    }
    /// The control law.
    pub fn law(&self) -> &L {
        &self.law
    }
    /// The HIL's state from its last heartbeat.
    pub fn hil_state(&self) -> Option<NodeState> {
        self.hil_state
    }
    /// Complete, valid sensor sets are arriving (one within the watchdog window).
    pub fn synced(&self) -> bool {
        self.last_set_us
            .is_some_and(|t| self.now_us.saturating_sub(t) <= self.watchdog_us())
    }
    /// The loop supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }
    /// The configuration.
    pub fn config(&self) -> &NodeConfig {
        &self.cfg
    }

    fn watchdog_us(&self) -> u64 {
        self.cfg.watchdog_cycles as u64 * self.cfg.cycle_us as u64
    }

    fn reject(&mut self, reason: RejectReason) {
        self.counters.count(reason);
    }

    /// Calls of the control law so far (`counters().control_steps`, without copying the
    /// counters).
    pub fn control_steps(&self) -> u32 {
        self.counters.control_steps
    }

    /// Handle one received frame. Bad frames are counted by reason and dropped; they never
    /// reach the control law. [`Node::receive`] followed by [`Node::send_deferred`].
    pub fn on_frame(&mut self, frame: &RawFrame, out: &mut impl FrameSink) {
        self.receive(frame, out);
        self.send_deferred(out);
    }

    /// The time-critical half of [`Node::on_frame`]: a frame that completes a sensor set runs
    /// the control step and queues `TorqueCmd` (after a Fault frame, if the step latched one),
    /// and returns `true`: the other frames due in that cycle wait for
    /// [`Node::send_deferred`] (or the next call of any other entry point, which sends them
    /// first). Returns `false` otherwise.
    pub fn receive(&mut self, frame: &RawFrame, out: &mut impl FrameSink) -> bool {
        self.send_deferred(out);
        self.accept(frame, out);
        self.deferred.is_some()
    }

    /// The work due after the last `TorqueCmd`, if [`Node::receive`] left any; nothing
    /// otherwise: the loop supervisor's timed checks of that step (a trip latches its fault
    /// here, so the torque is zero from the next cycle on; the Fault frame goes first), then
    /// the Telemetry, Heartbeat and Status of its cycle.
    pub fn send_deferred(&mut self, out: &mut impl FrameSink) {
        let Some(d) = self.deferred.take() else {
            return;
        };
        let k = d.cycle;
        if d.telemetry {
            self.supervise(k, out);
        }
        if d.telemetry && FrameKind::Telemetry.def().schedule.due(k) {
            if let Some(o) = self.last_output() {
                let t = o.telemetry;
                self.send_telemetry(t, out);
            }
        }
        if FrameKind::HeartbeatCtrl.def().schedule.due(k) {
            self.send_heartbeat(out);
        }
        if FrameKind::Status.def().schedule.due(k) {
            self.send_status(out);
        }
    }

    fn accept(&mut self, frame: &RawFrame, out: &mut impl FrameSink) {
        let view = match FrameView::new(frame) {
            Ok(v) => v,
            Err(e) => return self.reject(e.into()),
        };
        let Some(checker) = self.rx.get(view.kind()) else {
            return self.reject(RejectReason::UnexpectedFrame);
        };
        match checker.check(&view) {
            E2eStatus::Ok => {}
            E2eStatus::Lost(n) => {
                self.counters.lost_frames = self.counters.lost_frames.saturating_add(n as u32)
            }
            E2eStatus::Repeated => return self.reject(RejectReason::Repeated),
            E2eStatus::WrongSequence => return self.reject(RejectReason::WrongSequence),
            E2eStatus::Corrupted => return self.reject(RejectReason::BadCrc),
        }
        let decoded = match view.decode() {
            Ok(d) => d,
            Err(e) => return self.reject(e.into()),
        };
        let c = decoded.counter;
        let part = match decoded.message {
            Message::CycleStart(cs) => Part::Start(cs, c),
            Message::JointState(js) => Part::Joint(
                if view.kind() == FrameKind::JointStateArm1 {
                    0
                } else {
                    1
                },
                js,
                c,
            ),
            Message::Forces(f) => Part::Forces(f, c),
            Message::Command(cmd) => return self.command(cmd.command),
            Message::Heartbeat(h) => {
                self.hil_state = Some(h.state);
                return;
            }
            // Rx::get only admits the frames above.
            _ => return self.reject(RejectReason::UnexpectedFrame),
        };
        match self.asm.offer(part) {
            Offer::Pending => {}
            Offer::Mismatch => self.reject(RejectReason::CycleMismatch),
            Offer::Complete => self.on_set(out),
        }
    }

    /// [`Node::on_frame`] for a frame received at `now_us` (transports that timestamp frames,
    /// e.g. SocketCAN or an in-process bus): the sensor set is stamped with that time instead of
    /// the last tick's. Time never goes back. The watchdog still runs in [`Node::tick`].
    pub fn on_frame_at(&mut self, frame: &RawFrame, now_us: u64, out: &mut impl FrameSink) {
        self.now_us = self.now_us.max(now_us);
        self.on_frame(frame, out);
    }

    /// Advance time to `now_us` (monotonic µs; call at least once per cycle): watchdog and the
    /// timed heartbeat/status while no sensor data flows.
    pub fn tick(&mut self, now_us: u64, out: &mut impl FrameSink) {
        self.send_deferred(out);
        self.now_us = self.now_us.max(now_us);
        if self.sm.watchdog_armed() {
            let since = self
                .last_set_us
                .map_or(u64::MAX, |t| self.now_us.saturating_sub(t));
            if since > self.watchdog_us() {
                self.latch(FaultCode::SensorTimeout, out);
            }
        }
        if !self.synced() && self.now_us >= self.next_timed_low_rate_us {
            self.send_heartbeat(out);
            self.send_status(out);
        }
    }

    /// A fault found outside the node (bus-off, cycle overrun, ...): safe torque, Fault frame,
    /// latched until `FaultReset`.
    pub fn raise_fault(&mut self, code: FaultCode, out: &mut impl FrameSink) {
        self.send_deferred(out);
        self.latch(code, out);
    }

    /// The supervisor's check of the step of cycle `k` (its output was used).
    fn supervise(&mut self, k: u32, out: &mut impl FrameSink) {
        let (Some(o), Some(m)) = (self.last_output(), self.last_measurement.as_ref()) else {
            return;
        };
        let sample = Sample {
            e_track_m: o.e_track_m,
            e_lambda_n: o.telemetry.e_lambda_n,
            lambda_n: m.lambda_n,
            torque_limited: self.torque_limited,
        };
        if let Some(code) = self.supervisor.observe(k, &sample) {
            self.latch(code, out);
        }
    }

    fn latch(&mut self, code: FaultCode, out: &mut impl FrameSink) {
        if self.sm.on_fault(code) {
            if is_supervisor_fault(code) {
                self.counters.supervisor_trips = self.counters.supervisor_trips.saturating_add(1);
            }
            self.torque_nm = [0.0; 4];
            self.torque_limited = false;
            let f = Message::Fault(Fault {
                code,
                cycle: self.last_cycle,
            });
            out.send_message(&f, self.tx.fault.next_counter());
        }
    }

    fn command(&mut self, c: CommandKind) {
        match self.sm.on_command(c) {
            None => self.reject(RejectReason::CommandRejected),
            Some(effect) => {
                self.counters.commands = self.counters.commands.saturating_add(1);
                match effect {
                    Effect::None => {}
                    Effect::ResetLaw => {
                        self.law.reset();
                        self.supervisor.reset();
                    }
                    Effect::Resync => {
                        self.supervisor.reset();
                        self.rx.resync();
                        self.asm.clear();
                        self.last_set_us = None;
                    }
                    Effect::Compensation(on) => self.law.set_compensation(on),
                }
            }
        }
        if !self.sm.torque_enabled() {
            self.torque_nm = [0.0; 4];
        }
    }

    fn on_set(&mut self, out: &mut impl FrameSink) {
        let set = self.asm.set();
        let k = set.start.cycle;
        self.counters.sensor_sets = self.counters.sensor_sets.saturating_add(1);
        self.last_set_us = Some(self.now_us);
        self.last_cycle = k;
        self.sm.on_sensor_set();
        let mut u = [0.0f32; 4];
        let mut telemetry = false;
        if self.sm.torque_enabled() {
            // Built where it is kept, and the law reads it there.
            let m = self.last_measurement.insert(set.measurement());
            let next = 1 - self.out_slot;
            let o = &mut self.outputs[next];
            self.law.step_into(m, o);
            self.counters.control_steps = self.counters.control_steps.saturating_add(1);
            // The cheap checks, before the torque goes out: the law's own model fault (a
            // singular Jacobian gives zeros that are no command) and a non-finite torque.
            let model = o.model_fault;
            if model == ModelFault::None && o.u_nm.iter().all(|x| x.is_finite()) {
                u = o.u_nm;
                telemetry = true;
                self.torque_limited = o.torque_limited;
                self.out_slot = next;
                self.has_output = true;
            } else {
                let code = match model {
                    ModelFault::Singular => FaultCode::ModelSingular,
                    ModelFault::NonFinite => FaultCode::ModelNonFinite,
                    ModelFault::None => FaultCode::ControlOutputInvalid,
                };
                self.latch(code, out);
            }
        }
        let cmd = Message::TorqueCmd(TorqueCmd { cycle: k, u_nm: u });
        if !out
            .send_message(&cmd, self.tx.torque.next_counter())
            .is_clean()
        {
            // Saturated by the protocol range: a limit, not a fault.
            self.torque_limited = true;
        }
        self.torque_nm = if self.sm.torque_enabled() {
            clamp_to_protocol(u)
        } else {
            [0.0; 4]
        };
        self.deferred = Some(Deferred {
            cycle: k,
            telemetry,
        });
    }

    fn send_telemetry(&mut self, t: ctrl_core::Telemetry, out: &mut impl FrameSink) {
        let m = Message::Telemetry(Telemetry {
            e_m: t.e_m,
            ed_m_s: t.ed_m_s,
            e_lambda_n: t.e_lambda_n,
            e_fi_n: t.e_fi_n,
        });
        out.send_message(&m, self.tx.telemetry.next_counter());
    }

    fn low_rate_us(&self) -> u64 {
        LOW_RATE_PERIOD as u64 * self.cfg.cycle_us as u64
    }

    fn send_heartbeat(&mut self, out: &mut impl FrameSink) {
        let m = Message::Heartbeat(Heartbeat {
            sender: Sender::Controller,
            state: self.state(),
            count: self.heartbeats,
        });
        self.heartbeats = self.heartbeats.wrapping_add(1);
        out.send_message(&m, self.tx.heartbeat.next_counter());
        self.next_timed_low_rate_us = self.now_us + self.low_rate_us();
    }

    fn send_status(&mut self, out: &mut impl FrameSink) {
        let c = self.counters();
        let sat16 = |x: u32| x.min(u16::MAX as u32) as u16;
        let m = Message::Status(Status {
            state: self.state(),
            fault: self.fault(),
            compensation_on: self.law.compensation(),
            torque_limited: self.torque_limited,
            synced: self.synced(),
            gains: self.law.adaptive_gains(),
            last_reject: c.last_reject,
            reject_count: sat16(c.rejected_total()),
            lost_count: sat16(c.lost_frames),
            supervisor_trips: c.supervisor_trips.min(u8::MAX as u32) as u8,
        });
        out.send_message(&m, self.tx.status.next_counter());
    }
}

/// Faults found by the loop supervisor or the law's model checks (counted in
/// `Counters::supervisor_trips`).
fn is_supervisor_fault(code: FaultCode) -> bool {
    matches!(
        code,
        FaultCode::TrackingDiverged
            | FaultCode::ContactForceDiverged
            | FaultCode::ContactLost
            | FaultCode::TorqueSaturated
            | FaultCode::ModelSingular
            | FaultCode::ModelNonFinite
    )
}

/// Clamp to the TorqueCmd signal range, so the torque in force equals what went on the bus.
fn clamp_to_protocol(u: [f32; 4]) -> [f32; 4] {
    let s = &FrameKind::TorqueCmd.def().signals[can_protocol::field::torque_cmd::U1_NM];
    u.map(|x| x.clamp(s.min as f32, s.max as f32))
}
