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
    CommandAck, CommandKind, CycleStart, E2eChecker, E2eStatus, Fault, FaultCode, Forces,
    FrameKind, FrameView, Heartbeat, JointState, Message, NodeState, RawFrame, RejectReason,
    Sender, Status, StepCost, Telemetry, TorqueCmd, TxCounter, CYCLE_US, LOW_RATE_PERIOD,
};
use ctrl_core::{ArmSample, ControlOutput, Controller, ControllerConfig, Measurement, ModelFault};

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
    /// Budget of one control step (sensor frame in → `TorqueCmd` queued), µs: a step the
    /// caller reports longer ([`Node::end_step`]) latches `CycleOverrun`. Default: the whole
    /// cycle ([`DEFAULT_STEP_BUDGET_US`]).
    pub step_budget_us: u32,
}

/// Default step budget: one cycle, 1 000 µs. A step that takes the whole cycle has overrun it
/// (the next sensor set is due). Not the firmware's 20 µs latency target (3 400 instructions
/// at 170 MHz, `STEP_BUDGET_UNITS` in the firmware): today's step misses that one in most
/// cycles (docs/firmware.md), and a fault there would stop every run; a board that must meet
/// it sets `step_budget_us = 20`.
pub const DEFAULT_STEP_BUDGET_US: u32 = CYCLE_US;

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            watchdog_cycles: DEFAULT_WATCHDOG_CYCLES,
            cycle_us: CYCLE_US,
            max_delta: can_protocol::e2e::DEFAULT_MAX_DELTA,
            supervisor: SupervisorConfig::default(),
            step_budget_us: DEFAULT_STEP_BUDGET_US,
        }
    }
}

/// Number of reject-reason slots (index = wire code; slot 0 unused).
pub const REJECT_SLOTS: usize = RejectReason::MAX_CODE as usize + 1;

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
    ack: TxCounter,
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
    /// The node's time, µs: advanced by the forward steps of the caller's time source only,
    /// compared by wrapping differences (see [`Node::tick`]).
    now_us: u64,
    /// The caller's time at the last call that gave one.
    src_us: Option<u64>,
    last_set_us: Option<u64>,
    last_cycle: u32,
    /// The last accepted `CycleStart` (cycle and simulation time): the next one must continue it.
    cycle_ref: Option<(u32, u32)>,
    /// The time handed to the law: continuous across the µs wrap of `sim_time_us`.
    law_time: LawTime,
    /// When the next timed heartbeat/status is due (`None`: now).
    next_timed_low_rate_us: Option<u64>,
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
    /// The firmware's last step-cost window, reported in Status ([`Node::set_step_cost`]).
    step_cost: Option<StepCost>,
    plausible: Plausibility,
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
            src_us: None,
            last_set_us: None,
            last_cycle: 0,
            cycle_ref: None,
            law_time: LawTime::at(0),
            next_timed_low_rate_us: None,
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
            step_cost: None,
            plausible: Plausibility::new(cfg.cycle_us),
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
            .is_some_and(|t| self.now_us.wrapping_sub(t) <= self.watchdog_us())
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
            // A step ran: its deferred part (the controller's state bounds), then the timed
            // supervisor checks.
            self.law.after_step();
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
        // A sensor part is bound to its cycle: its CRC is checked with the high bits of the
        // cycle its tag names next to the node's (current or next), so one replayed 256·n
        // cycles late fails it (`BadCrc`) and leaves the E2E state to the genuine one.
        let view = match self.cycle_ref {
            Some((k, _)) => FrameView::in_cycle(frame, k),
            None => FrameView::new(frame),
        };
        let view = match view {
            Ok(v) => v,
            Err(e) => return self.reject(e.into()),
        };
        if view.kind().cycle_bound() && self.cycle_ref.is_none() {
            // No cycle yet (power-up, fault reset): the part's cycle, and so its CRC, is unknown.
            return self.reject(RejectReason::CycleMismatch);
        }
        let Some(checker) = self.rx.get(view.kind()) else {
            return self.reject(RejectReason::UnexpectedFrame);
        };
        // To undo the check for a CycleStart that is not the reference (below).
        let (e2e_before, lost_before) = (*checker, self.counters.lost_frames);
        match checker.check(&view) {
            E2eStatus::Ok => {}
            E2eStatus::Lost(n) => {
                self.counters.lost_frames = self.counters.lost_frames.saturating_add(n as u32)
            }
            // A command out of sequence (a restarted sender, a duplicate) is still answered,
            // and a Stop is still executed.
            s @ (E2eStatus::Repeated | E2eStatus::WrongSequence)
                if view.kind() == FrameKind::Command =>
            {
                let reason = if s == E2eStatus::Repeated {
                    RejectReason::Repeated
                } else {
                    RejectReason::WrongSequence
                };
                return self.command_out_of_sequence(&view, reason, out);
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
            Message::CycleStart(cs) => {
                if !self.continues(&cs) {
                    if self.sm.torque_enabled() {
                        // Not the reference (a replayed or forged one): it must not take the
                        // alive counter of the genuine CycleStart (which would then be
                        // `Repeated`), nor count frames lost.
                        self.rx.cycle_start = e2e_before;
                        self.counters.lost_frames = lost_before;
                    }
                    return self.reject(RejectReason::CycleMismatch);
                }
                Part::Start(cs, c)
            }
            Message::JointState(js) => {
                let arm = usize::from(view.kind() != FrameKind::JointStateArm1);
                if !self.plausible.joint(arm, &js, c, self.sm.torque_enabled()) {
                    return self.reject(RejectReason::Implausible);
                }
                Part::Joint(arm, js, c)
            }
            Message::Forces(f) => {
                if !self.plausible.forces(&f) {
                    return self.reject(RejectReason::Implausible);
                }
                Part::Forces(f, c)
            }
            Message::Command(cmd) => {
                let result = self.command(cmd.command);
                return self.ack(cmd.command, c, result, out);
            }
            Message::Heartbeat(h) => {
                self.hil_state = Some(h.state);
                return;
            }
            // Rx::get only admits the frames above.
            _ => return self.reject(RejectReason::UnexpectedFrame),
        };
        let offer = self.asm.offer(part);
        if offer == Offer::Mismatch {
            return self.reject(RejectReason::CycleMismatch);
        }
        match part {
            Part::Start(cs, _) => self.take_cycle_start(&cs),
            Part::Joint(arm, js, tag) => {
                self.plausible.take(arm, &js, tag);
                // The set is not complete yet (Forces comes last): the law may do this arm's
                // share of the step now, while the rest of the set is on the bus.
                if offer == Offer::Pending && self.sm.torque_enabled() {
                    let sample = ArmSample {
                        q_rad: js.q_rad,
                        qd_rad_s: js.qd_rad_s,
                        qm_rad: js.qm_rad,
                        qmd_rad_s: js.qmd_rad_s,
                    };
                    self.law.prepare_arm(arm, &sample, self.law_time.us());
                }
            }
            Part::Forces(..) => {}
        }
        if offer == Offer::Complete {
            self.on_set(out);
        }
    }

    /// Whether `cs` continues the last accepted `CycleStart`: its cycle 1 ..= `max_delta`
    /// cycles on, its simulation time not back and at most one cycle length per cycle on
    /// (wrapping differences: the µs time wraps after 71.6 min). The first one after power-up
    /// or a fault reset continues nothing and is taken. Outside `Running` a break is taken as
    /// the new reference (the HIL restarted: the next one continues it); in `Running` it is
    /// not, so the law never sees its time or cycle jump: a stream that does not continue
    /// the old one starves the watchdog.
    fn continues(&mut self, cs: &CycleStart) -> bool {
        let Some((c0, t0)) = self.cycle_ref else {
            return true;
        };
        let dc = cs.cycle.wrapping_sub(c0);
        let dt = cs.sim_time_us.wrapping_sub(t0);
        let ok = (1..=u32::from(self.rx_max_delta())).contains(&dc)
            && u64::from(dt) <= u64::from(dc) * u64::from(self.cfg.cycle_us);
        if !ok && !self.sm.torque_enabled() {
            self.cycle_ref = Some((cs.cycle, cs.sim_time_us));
            self.law_time = LawTime::at(cs.sim_time_us);
        }
        ok
    }

    /// An accepted `CycleStart`: the reference for the next one, and the law's time.
    fn take_cycle_start(&mut self, cs: &CycleStart) {
        match self.cycle_ref {
            Some((_, t0)) => self.law_time.add_us(cs.sim_time_us.wrapping_sub(t0)),
            None => self.law_time = LawTime::at(cs.sim_time_us),
        }
        self.cycle_ref = Some((cs.cycle, cs.sim_time_us));
    }

    fn rx_max_delta(&self) -> u8 {
        self.cfg.max_delta.max(1)
    }

    /// [`Node::on_frame`] for a frame received at `now_us` (transports that timestamp frames,
    /// e.g. SocketCAN or an in-process bus): the sensor set is stamped with that time instead of
    /// the last tick's. Time never goes back. The watchdog still runs in [`Node::tick`].
    pub fn on_frame_at(&mut self, frame: &RawFrame, now_us: u64, out: &mut impl FrameSink) {
        self.advance(now_us);
        self.on_frame(frame, out);
    }

    /// Advance time to `now_us` (monotonic µs; call at least once per cycle): watchdog and the
    /// timed heartbeat/status while no sensor data flows.
    ///
    /// The node's own time moves by the forward steps of `now_us` only: a source that jumps
    /// back (a clock reset, a HIL restarting its simulated time) is taken as the new base, so
    /// the watchdog keeps counting from where it was instead of waiting for the source to
    /// catch up; a source that jumps ahead trips the watchdog (the safe side). Times are
    /// compared by wrapping differences, so no value of `now_us`, up to `u64::MAX` and across
    /// its wrap, overflows or floods the bus.
    pub fn tick(&mut self, now_us: u64, out: &mut impl FrameSink) {
        self.send_deferred(out);
        self.advance(now_us);
        if self.sm.watchdog_armed() {
            let since = self
                .last_set_us
                .map_or(u64::MAX, |t| self.now_us.wrapping_sub(t));
            if since > self.watchdog_us() {
                self.latch(FaultCode::SensorTimeout, out);
            }
        }
        let due = self
            .next_timed_low_rate_us
            .is_none_or(|t| self.now_us.wrapping_sub(t) < 1 << 63);
        if !self.synced() && due {
            self.send_heartbeat(out);
            self.send_status(out);
        }
    }

    /// Take the caller's time `src_us`: the node's time moves by its forward step.
    fn advance(&mut self, src_us: u64) {
        match self.src_us {
            // The first time given is the node's time (as before any source was seen).
            None => self.now_us = src_us,
            Some(prev) if src_us >= prev => self.now_us = self.now_us.wrapping_add(src_us - prev),
            // Backwards: a new base, no step.
            Some(_) => {}
        }
        self.src_us = Some(src_us);
    }

    /// The caller measured the control step just run ([`Node::receive`] that returned `true`)
    /// at `step_us`: beyond `NodeConfig::step_budget_us` it latches `CycleOverrun` (safe
    /// torque from now on, Fault frame). Returns whether it did. One comparison; the firmware
    /// calls it with its step counter converted to µs.
    pub fn end_step(&mut self, step_us: u32, out: &mut impl FrameSink) -> bool {
        if step_us <= self.cfg.step_budget_us || !self.sm.torque_enabled() {
            return false;
        }
        self.latch(FaultCode::CycleOverrun, out);
        true
    }

    /// A fault found outside the node (bus-off, ...): safe torque, Fault frame, latched until
    /// `FaultReset`.
    pub fn raise_fault(&mut self, code: FaultCode, out: &mut impl FrameSink) {
        self.send_deferred(out);
        self.latch(code, out);
    }

    /// The control-step cost the board measured over its last report window, sent in every
    /// following Status frame (`None`, the default: "not available", as on a host node).
    pub fn set_step_cost(&mut self, cost: Option<StepCost>) {
        self.step_cost = cost;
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

    /// A `Command` whose alive counter is out of sequence (`reason`: `Repeated` or
    /// `WrongSequence`) but whose CRC is good. `Stop`, the command to the safe state, is
    /// executed all the same: a sender that restarted its counter must still be able to stop
    /// the node, and a duplicated Stop changes nothing. Every other command is rejected for
    /// `reason`. Either way it is answered.
    fn command_out_of_sequence(
        &mut self,
        view: &FrameView<'_>,
        reason: RejectReason,
        out: &mut impl FrameSink,
    ) {
        let decoded = match view.decode() {
            Ok(d) => d,
            Err(e) => return self.reject(e.into()),
        };
        let Message::Command(cmd) = decoded.message else {
            return self.reject(RejectReason::UnexpectedFrame);
        };
        let result = if cmd.command == CommandKind::Stop {
            self.command(cmd.command)
        } else {
            self.reject(reason);
            Some(reason)
        };
        self.ack(cmd.command, decoded.counter, result, out);
    }

    /// Answer the command frame with alive counter `counter`: executed (`result` `None`) or why not.
    fn ack(
        &mut self,
        command: CommandKind,
        counter: u8,
        result: Option<RejectReason>,
        out: &mut impl FrameSink,
    ) {
        let m = Message::CommandAck(CommandAck {
            command,
            command_counter: counter,
            result,
            state: self.state(),
        });
        out.send_message(&m, self.tx.ack.next_counter());
    }

    /// Execute `c` if the state allows it; `Some(CommandRejected)` (counted) if not.
    fn command(&mut self, c: CommandKind) -> Option<RejectReason> {
        let result = match self.sm.on_command(c) {
            None => {
                self.reject(RejectReason::CommandRejected);
                Some(RejectReason::CommandRejected)
            }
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
                        self.cycle_ref = None;
                        self.plausible.forget();
                    }
                    Effect::Compensation(on) => self.law.set_compensation(on),
                }
                None
            }
        };
        if !self.sm.torque_enabled() {
            self.torque_nm = [0.0; 4];
        }
        result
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
            m.t_us = self.law_time.us();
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
        self.next_timed_low_rate_us = Some(self.now_us.wrapping_add(self.low_rate_us()));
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
            step_cost: self.step_cost,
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

/// The TorqueCmd signal range, N·m, in f32 at compile time (converting the table's f64 at run
/// time is a soft-float call per bound on the M4F).
const TORQUE_RANGE_NM: (f32, f32) = {
    let s = &can_protocol::DEFS[FrameKind::TorqueCmd as usize].signals
        [can_protocol::field::torque_cmd::U1_NM];
    (s.min as f32, s.max as f32)
};

/// Clamp to the TorqueCmd signal range, so the torque in force equals what went on the bus.
/// NaN stays NaN (as with `f32::clamp`).
fn clamp_to_protocol(u: [f32; 4]) -> [f32; 4] {
    let (lo, hi) = TORQUE_RANGE_NM;
    u.map(|x| {
        if x < lo {
            lo
        } else if x > hi {
            hi
        } else {
            x
        }
    })
}

/// The law's time: whole seconds and µs, advanced by the simulation-time steps of accepted
/// `CycleStart`s, so it runs on where the 32-bit µs time wraps (after 71.6 min). Converted
/// like `SensorSet::measurement` converts the frame's time (the same f32 value while the
/// frame's time has not wrapped).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct LawTime {
    whole_s: u32,
    rem_us: u32,
}

impl LawTime {
    fn at(us: u32) -> Self {
        Self {
            whole_s: us / 1_000_000,
            rem_us: us % 1_000_000,
        }
    }
    /// Add `dt_us` (at most `max_delta` cycles: a few thousand µs, so one carry at most in
    /// practice; the loop handles any).
    fn add_us(&mut self, dt_us: u32) {
        let mut rem = u64::from(self.rem_us) + u64::from(dt_us);
        while rem >= 1_000_000 {
            rem -= 1_000_000;
            self.whole_s = self.whole_s.wrapping_add(1);
        }
        self.rem_us = rem as u32;
    }
    fn us(&self) -> u64 {
        u64::from(self.whole_s) * 1_000_000 + u64::from(self.rem_us)
    }
}

/// Plausibility of sensor values that decode (checked in the node, so the decoder stays the
/// HIL's too, where a saturated torque is a legal value):
/// - a value at an end of its signal's range (within half a resolution step) is what the
///   sender's encoder makes of anything it cannot represent, +∞ among it: not a measurement;
/// - a link or motor angle that moved further since the arm's last accepted frame than the
///   velocity range allows in that many cycles (±10.48575 rad/s · 1 ms per cycle) is a jump
///   no joint makes.
///
/// - a joint state whose four angles are bit for bit those of the arm's last accepted frame
///   while one of its velocities is at least [`FROZEN_RATE_RAD_S`] is frozen.
///
/// Per cycle: 21 compares for the range ends and 8 differences for the jumps, no division.
/// Speed above which a joint state whose angles did not change is frozen: 0.1 rad/s moves an
/// angle by 100 µrad = 100 quanta per 1 ms cycle, so a real joint would need ±200 rad/s² (the
/// motor's limit gives under 80: 200 N·m on J_m = 5 kg·m² with the transmission's help) to
/// end the cycle where it began.
pub const FROZEN_RATE_RAD_S: f32 = 0.1;

#[derive(Clone, Copy, Debug)]
struct Plausibility {
    angle_end: f32,
    rate_end: f32,
    force_end: f32,
    /// Largest angle change per cycle, rad.
    step_rad: f32,
    /// Per arm: the last accepted angles (q1, q2, qm1, qm2) and their cycle tag.
    last: [Option<([f32; 4], u8)>; 2],
}

impl Plausibility {
    fn new(cycle_us: u32) -> Self {
        let js = FrameKind::JointStateArm1.def().signals;
        let fs = FrameKind::Forces.def().signals;
        let end = |s: &can_protocol::Signal| (s.max - 0.5 * s.factor) as f32;
        Self {
            angle_end: end(&js[2]),
            rate_end: end(&js[4]),
            force_end: end(&fs[2]),
            step_rad: (js[4].max * f64::from(cycle_us) * 1e-6) as f32,
            last: [None; 2],
        }
    }
    fn forget(&mut self) {
        self.last = [None; 2];
    }
    fn inside(x: &[f32], end: f32) -> bool {
        x.iter().all(|v| v.abs() < end)
    }
    fn angles(js: &JointState) -> [f32; 4] {
        [js.q_rad[0], js.q_rad[1], js.qm_rad[0], js.qm_rad[1]]
    }
    /// Whether `js` (tag `tag`) is plausible. A jump is rejected; outside Running (`running`
    /// false) the jumped angles also become the reference, so one forged frame costs at most
    /// the next genuine one and never locks the node out of its data; in Running they do not,
    /// so the law never sees the jump (a stream that stays jumped starves the watchdog).
    fn joint(&mut self, arm: usize, js: &JointState, tag: u8, running: bool) -> bool {
        let a = Self::angles(js);
        if !(Self::inside(&a, self.angle_end)
            && Self::inside(&js.qd_rad_s, self.rate_end)
            && Self::inside(&js.qmd_rad_s, self.rate_end))
        {
            return false;
        }
        let Some((last, last_tag)) = self.last.get(arm).copied().flatten() else {
            return true;
        };
        if a == last {
            // Frozen: not one angle moved by a quantum although a joint reports a speed that
            // moves it by a hundred per cycle.
            let moving = |v: &[f32; 2]| v.iter().any(|x| x.abs() >= FROZEN_RATE_RAD_S);
            return !(moving(&js.qd_rad_s) || moving(&js.qmd_rad_s));
        }
        let max = self.step_rad * f32::from(tag.wrapping_sub(last_tag).max(1));
        let ok = a.iter().zip(last).all(|(x, y)| (x - y).abs() <= max);
        if !ok && !running {
            self.take(arm, js, tag);
        }
        ok
    }
    fn take(&mut self, arm: usize, js: &JointState, tag: u8) {
        if let Some(slot) = self.last.get_mut(arm) {
            *slot = Some((Self::angles(js), tag));
        }
    }
    fn forces(&self, f: &Forces) -> bool {
        Self::inside(&f.fe_n, self.force_end) && f.lambda_n.abs() < self.force_end
    }
}
