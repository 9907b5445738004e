//! The node under adversarial but CRC-valid traffic: each test is a frame sequence that the
//! node mishandled before its fix (clock and time edges, commands out of sequence, replays,
//! implausible values, overruns).

use can_protocol::*;
use ctrl_core::{ControlOutput, Measurement};
use ctrl_node::{ClockMode, ControlLaw, Node, NodeClock, NodeConfig};

/// A law that records the time and inputs of every step and returns a fixed torque.
#[derive(Clone, Debug, Default)]
struct Recorder {
    steps: Vec<Measurement>,
}

impl ControlLaw for Recorder {
    fn step(&mut self, m: &Measurement) -> ControlOutput {
        self.steps.push(*m);
        ControlOutput {
            u_nm: U,
            ..Default::default()
        }
    }
    fn reset(&mut self) {}
    fn set_compensation(&mut self, _: bool) {}
    fn compensation(&self) -> bool {
        true
    }
    fn adaptive_gains(&self) -> [f32; 3] {
        [0.0; 3]
    }
}

const U: [f32; 4] = [1.5, -2.0, 3.25, -4.0];
const GRACE_US: u64 = 500_000;

/// The HIL and the board around one node: frames go through the node's clock first (as in the
/// firmware and the SIL process) when there is one.
struct Rig {
    node: Node<Recorder>,
    clock: Option<NodeClock>,
    /// The board's (local) time, µs.
    local_us: u64,
    /// The HIL's next cycle and its simulation time.
    k: u32,
    t_us: u32,
    cmd: TxCounter,
    hb: TxCounter,
    out: Vec<Message>,
}

fn joints(k: u32) -> [JointState; 2] {
    // 0.1 rad/s: 1e-4 rad per cycle, consistent with the velocities sent.
    let q = 0.3 + k as f32 * 1e-4;
    let js = |arm| JointState {
        arm,
        q_rad: [q, -q],
        qd_rad_s: [0.1, -0.1],
        qm_rad: [q + 0.01, -q - 0.01],
        qmd_rad_s: [0.1, -0.1],
    };
    [js(Arm::Arm1), js(Arm::Arm2)]
}

fn forces() -> Forces {
    Forces {
        fe_n: [10.0, 0.0, -10.0, 0.0],
        lambda_n: 10.0,
    }
}

fn set(k: u32, t_us: u32) -> [RawFrame; 4] {
    encode_sensor_set(k, t_us, &joints(k), &forces()).map(|e| e.frame)
}

impl Rig {
    fn new(clock: Option<ClockMode>, local_us: u64) -> Self {
        let mut r = Self {
            node: Node::new(NodeConfig::default(), Recorder::default()),
            clock: clock.map(NodeClock::new),
            local_us,
            k: 1000,
            t_us: 999_000,
            cmd: TxCounter::new(),
            hb: TxCounter::new(),
            out: vec![],
        };
        r.tick();
        r
    }
    fn lockstep() -> Self {
        Self::new(Some(ClockMode::Lockstep { grace_us: GRACE_US }), 0)
    }
    fn now(&self) -> u64 {
        match &self.clock {
            Some(c) => c.now_us(self.local_us),
            None => self.local_us,
        }
    }
    fn tick(&mut self) {
        let now = self.now();
        let out = &mut self.out;
        self.node.tick(now, &mut |f: RawFrame| {
            out.push(Message::decode(&f).expect("node frames decode").message)
        });
    }
    fn deliver(&mut self, f: &RawFrame) {
        if let Some(c) = &mut self.clock {
            c.on_frame(f, self.local_us);
        }
        self.tick();
        let out = &mut self.out;
        self.node.on_frame(f, &mut |f: RawFrame| {
            out.push(Message::decode(&f).expect("node frames decode").message)
        });
    }
    /// Let `us` of board time pass (in 1 ms steps, ticking).
    fn wait(&mut self, us: u64) {
        for _ in 0..us / 1000 {
            self.local_us = self.local_us.wrapping_add(1000);
            self.tick();
        }
    }
    /// One HIL cycle: its four sensor frames, then 1 ms passes.
    fn cycle(&mut self) {
        for f in set(self.k, self.t_us) {
            self.deliver(&f);
        }
        self.advance();
    }
    fn advance(&mut self) {
        self.k += 1;
        self.t_us = self.t_us.wrapping_add(1000);
        self.local_us = self.local_us.wrapping_add(1000);
    }
    fn command_with(&mut self, c: CommandKind, counter: u8) {
        let f = Message::Command(Command { command: c })
            .encode(counter)
            .frame;
        self.deliver(&f);
    }
    fn command(&mut self, c: CommandKind) {
        let n = self.cmd.next_counter();
        self.command_with(c, n);
    }
    fn hil_heartbeat(&mut self) {
        let f = Message::Heartbeat(Heartbeat {
            sender: Sender::Hil,
            state: NodeState::Running,
            count: 0,
        })
        .encode(self.hb.next_counter())
        .frame;
        self.deliver(&f);
    }
    fn start(&mut self) {
        self.cycle();
        assert_eq!(self.node.state(), NodeState::Ready);
        self.command(CommandKind::Start);
        assert_eq!(self.node.state(), NodeState::Running);
        self.cycle();
    }
    fn faults(&self) -> Vec<Fault> {
        self.out
            .iter()
            .filter_map(|m| match m {
                Message::Fault(f) => Some(*f),
                _ => None,
            })
            .collect()
    }
    fn acks(&self) -> Vec<CommandAck> {
        self.out
            .iter()
            .filter_map(|m| match m {
                Message::CommandAck(a) => Some(*a),
                _ => None,
            })
            .collect()
    }
    fn count(&self, kind: FrameKind) -> usize {
        self.out.iter().filter(|m| m.kind() == kind).count()
    }
    fn law_times(&self) -> Vec<f32> {
        self.node
            .law()
            .steps
            .iter()
            .map(|m| m.t_us as f32 * 1e-6)
            .collect()
    }
}

fn strictly_increasing(t: &[f32]) -> bool {
    t.windows(2).all(|w| w[1] > w[0])
}

/// Times near `u64::MAX` overflowed (`now + 100 ms`): a panic in debug builds, and in
/// release a heartbeat and Status on every tick.
#[test]
fn node_time_near_u64_max_neither_panics_nor_floods() {
    let mut r = Rig::new(None, u64::MAX - 150_000);
    r.start();
    r.out.clear();
    for _ in 0..300 {
        r.cycle();
    }
    assert_eq!(r.node.state(), NodeState::Running, "{:?}", r.faults());
    // Exactly the slotted ones (k mod 100 = 3 and 5), across the wrap of the board's time.
    assert_eq!(r.count(FrameKind::HeartbeatCtrl), 3);
    assert_eq!(r.count(FrameKind::Status), 3);
    // Without sensor data: the timed pair every 100 ms, not every tick.
    r.out.clear();
    r.wait(1_000_000);
    assert_eq!(r.node.state(), NodeState::Fault);
    assert!(
        r.count(FrameKind::HeartbeatCtrl) <= 11,
        "{}",
        r.count(FrameKind::HeartbeatCtrl)
    );
}

/// In lockstep any frame ended the clock's silence, so with only the HIL's heartbeat on
/// the bus the node kept Running on its last torque for ever.
#[test]
fn lockstep_watchdog_trips_when_only_heartbeats_arrive() {
    let mut r = Rig::lockstep();
    r.start();
    let stopped_at = r.local_us;
    for _ in 0..2_500 {
        r.hil_heartbeat();
        r.local_us += 1000;
        if r.node.state() == NodeState::Fault {
            break;
        }
    }
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
    assert_eq!(r.node.torque_nm(), [0.0; 4]);
    // The grace of the lockstep clock plus the watchdog's five cycles.
    let took = r.local_us - stopped_at;
    assert!(took <= GRACE_US + 7_000, "tripped after {took} µs");
}

/// The lockstep clock took the time of any CRC-valid CycleStart, also one the node
/// rejected: one 10 s ahead faulted the node, and the watchdog was blind for those 10 s after.
#[test]
fn a_rejected_cycle_start_far_ahead_moves_neither_clock_nor_node() {
    let mut r = Rig::lockstep();
    r.start();
    // The next alive counter (E2E passes), but a cycle whose tag is not its counter: rejected.
    let forged = Message::CycleStart(CycleStart {
        cycle: r.k + 5_000,
        sim_time_us: r.t_us + 10_000_000,
    })
    .encode(r.k as u8)
    .frame;
    r.deliver(&forged);
    assert_eq!(
        r.node.counters().rejected(RejectReason::CycleMismatch),
        1,
        "{:?}",
        r.node.counters()
    );
    for _ in 0..50 {
        r.cycle();
    }
    assert_eq!(r.node.state(), NodeState::Running, "{:?}", r.faults());
    // The watchdog is not blind: CycleStarts alone (no joint states) trip it within its window.
    for _ in 0..10 {
        let cs = set(r.k, r.t_us)[0];
        r.deliver(&cs);
        r.advance();
    }
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
}

/// After the HIL restarted its command counter its Stop was rejected (WrongSequence) and
/// the node kept Running; no command was ever answered.
#[test]
fn stop_is_honoured_after_the_sender_restarts_its_counter_and_every_command_is_answered() {
    let mut r = Rig::new(None, 5_000_000);
    r.command(CommandKind::CompensationOn); // counter 0
    r.start(); // Start: counter 1
    for _ in 0..20 {
        r.command(CommandKind::CompensationOn); // counters 2 ..= 21
    }
    r.cycle();
    // The HIL restarts: its counter is 0 again, 21 back.
    r.command_with(CommandKind::Stop, 0);
    assert_eq!(r.node.state(), NodeState::Ready);
    r.cycle();
    assert_eq!(r.node.torque_nm(), [0.0; 4]);
    // A duplicated Stop is executed again (it changes nothing) and answered again.
    r.command_with(CommandKind::Stop, 0);
    // Any other command out of sequence is answered with the reason and not executed.
    r.command_with(CommandKind::Start, 0);
    assert_eq!(r.node.state(), NodeState::Ready);
    r.command_with(CommandKind::Start, 1);
    assert_eq!(r.node.state(), NodeState::Running);
    // Not allowed in this state: answered as rejected.
    r.command_with(CommandKind::Start, 2);
    let acks = r.acks();
    assert_eq!(acks.len(), 1 + 1 + 20 + 5, "{acks:?}");
    let ack = |command, command_counter, result, state| CommandAck {
        command,
        command_counter,
        result,
        state,
    };
    assert_eq!(
        acks[0],
        ack(CommandKind::CompensationOn, 0, None, NodeState::Init)
    );
    assert_eq!(
        acks[1],
        ack(CommandKind::Start, 1, None, NodeState::Running)
    );
    assert_eq!(
        acks[22..],
        [
            ack(CommandKind::Stop, 0, None, NodeState::Ready),
            ack(CommandKind::Stop, 0, None, NodeState::Ready),
            ack(
                CommandKind::Start,
                0,
                Some(RejectReason::Repeated),
                NodeState::Ready
            ),
            ack(CommandKind::Start, 1, None, NodeState::Running),
            ack(
                CommandKind::Start,
                2,
                Some(RejectReason::CommandRejected),
                NodeState::Running
            ),
        ]
    );
}

/// A −1 s jump of the simulation time (and a cycle counter 256 back, which the 8-bit tag
/// cannot see) reached the law: its torque swung for several cycles.
#[test]
fn time_and_cycle_jumps_in_running_never_reach_the_law() {
    let mut r = Rig::new(None, 5_000_000);
    r.start();
    for _ in 0..5 {
        r.cycle();
    }
    // One cycle with the simulation time 1 s back, then the genuine stream again.
    let back = set(r.k, r.t_us - 1_000_000);
    for f in &back {
        r.deliver(f);
    }
    r.advance();
    // One cycle whose counter is 256 back (same tag, same alive counter).
    let old = set(r.k - 256, r.t_us);
    for f in &old {
        r.deliver(f);
    }
    r.advance();
    for _ in 0..3 {
        r.cycle();
    }
    assert_eq!(r.node.state(), NodeState::Running, "{:?}", r.faults());
    // Both CycleStarts (the node stays in the cycle before the first; the first one's parts
    // wait as the next cycle's and are dropped); the second cycle's parts are bound to a cycle
    // 256 back, so their CRC fails in the node's cycle.
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::CycleMismatch), 2);
    assert_eq!(c.rejected(RejectReason::BadCrc), 3);
    // The two rejected CycleStarts do not move their checker: the next genuine one counts both
    // cycles' CycleStarts lost, each part stream the one cycle whose parts failed their CRC.
    assert_eq!(c.lost_frames, 2 + 3);
    let t = r.law_times();
    assert!(strictly_increasing(&t), "{t:?}");
    assert!(t.iter().all(|&t| t > 0.99), "{t:?}");
    // A HIL that goes on from the jumped time is never followed in Running: the watchdog trips.
    let steps = r.node.law().steps.len();
    r.t_us -= 1_000_000;
    for _ in 0..10 {
        r.cycle();
    }
    assert_eq!(r.node.law().steps.len(), steps);
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
}

/// A backward jump of the board's clock blinded the watchdog for the jump's length (the
/// node waited for the clock to catch up).
#[test]
fn a_backward_clock_jump_does_not_blind_the_watchdog() {
    let mut r = Rig::new(None, 20_000_000);
    r.start();
    r.cycle();
    r.local_us = 1_000_000; // 19 s back, and the sensor data stops.
    r.wait(7_000);
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
}

/// The µs simulation time wraps after 71.6 min: the law's time fell back to 0 and the
/// lockstep clock stood still (the watchdog blind) until the plant's time caught up.
#[test]
fn simulation_time_wrap_is_continuous_for_the_law_and_the_clock() {
    let mut r = Rig::lockstep();
    r.t_us = u32::MAX - 50_000;
    r.start();
    for _ in 0..100 {
        r.cycle();
    }
    assert_eq!(r.node.state(), NodeState::Running, "{:?}", r.faults());
    assert_eq!(r.node.counters().rejected_total(), 0);
    let t = r.law_times();
    assert!(strictly_increasing(&t), "{t:?}");
    assert!(t.last().unwrap() > &4295.0, "{t:?}");
    // And the watchdog still sees the sensor data stop.
    for _ in 0..10 {
        let cs = set(r.k, r.t_us)[0];
        r.deliver(&cs);
        r.advance();
    }
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
}

/// No plausibility: +∞ at the HIL arrived as a saturated 1000 N and was used, and so were
/// frozen joint states and one-cycle jumps of 3 rad.
#[test]
fn implausible_sensor_values_never_reach_the_law() {
    let mut r = Rig::new(None, 5_000_000);
    r.start();
    let steps = |r: &Rig| r.node.law().steps.len();
    let reject = |r: &Rig| r.node.counters().rejected(RejectReason::Implausible);
    // +∞ contact force: the HIL's encoder saturates it to +1000 N (and flags it).
    let mut f = forces();
    f.lambda_n = f32::INFINITY;
    let enc = encode_sensor_set(r.k, r.t_us, &joints(r.k), &f);
    assert!(!enc[3].report.is_clean());
    let n = steps(&r);
    for e in &enc {
        r.deliver(&e.frame);
    }
    r.advance();
    assert_eq!((steps(&r), reject(&r)), (n, 1));
    // A 3 rad jump of one link angle in one cycle.
    let mut j = joints(r.k);
    j[1].q_rad[0] += 3.0;
    for e in encode_sensor_set(r.k, r.t_us, &j, &forces()) {
        r.deliver(&e.frame);
    }
    r.advance();
    assert_eq!((steps(&r), reject(&r)), (n, 2));
    // Frozen: the last accepted angles again, with the velocities saying 0.1 rad/s.
    r.cycle();
    let frozen = joints(r.k - 1);
    for e in encode_sensor_set(r.k, r.t_us, &frozen, &forces()) {
        r.deliver(&e.frame);
    }
    r.advance();
    assert_eq!((steps(&r), reject(&r)), (n + 1, 4));
    // Genuine data goes on being used, and no step saw anything implausible.
    r.cycle();
    assert_eq!(steps(&r), n + 2);
    assert_eq!(r.node.state(), NodeState::Running);
    assert!(r
        .node
        .law()
        .steps
        .iter()
        .all(|m| m.lambda_n < 999.0 && m.q_rad.iter().all(|q| q.abs() < 1.0)));
}

/// `CycleOverrun` was documented as raised, but nothing raised it. The node does now when
/// the caller reports a control step beyond its budget (the firmware measures it).
#[test]
fn a_step_over_its_budget_latches_cycle_overrun() {
    let mut r = Rig::new(None, 5_000_000);
    r.start();
    let budget = r.node.config().step_budget_us;
    let mut sink = |f: RawFrame| r.out.push(Message::decode(&f).unwrap().message);
    assert!(
        !r.node.end_step(budget, &mut sink),
        "the budget itself is inside"
    );
    assert!(r.node.end_step(budget + 1, &mut sink));
    assert_eq!(r.node.fault(), FaultCode::CycleOverrun);
    assert_eq!(r.node.torque_nm(), [0.0; 4]);
    assert_eq!(
        r.faults().last().map(|f| f.code),
        Some(FaultCode::CycleOverrun)
    );
    r.cycle();
    assert_eq!(r.node.fault(), FaultCode::CycleOverrun, "latched");
}

/// Found by the fuzz harness in the plausibility check itself: outside Running one forged
/// joint state far from the real pose, taken as the arm's reference (the first after a
/// reset), made every genuine frame after it a "jump": the node never reached Ready again.
#[test]
fn one_forged_joint_state_does_not_lock_the_node_out_of_its_data() {
    let mut r = Rig::new(None, 5_000_000);
    let mut j = joints(r.k);
    j[0].q_rad[0] += 1.0;
    let forged = encode_sensor_set(r.k, r.t_us, &j, &forces());
    // The first cycle starts (a part before the first CycleStart has no known cycle and is
    // rejected), then arm 1's joint state of that cycle comes 1 rad off, before the genuine one.
    let genuine = set(r.k, r.t_us);
    r.deliver(&genuine[0]);
    r.deliver(&forged[1].frame);
    for f in &genuine[1..] {
        r.deliver(f);
    }
    r.advance();
    for _ in 0..9 {
        r.cycle();
    }
    // The forged part completes the first set (it came with the right tag); one genuine frame
    // is rejected against it, then the genuine stream is used again.
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::Implausible), 1);
    assert!(c.sensor_sets >= 9, "{c:?}");
    assert_eq!(r.node.state(), NodeState::Ready);
}

/// Sensor frames of cycle `k` whose values tell the cycles apart and pass every plausibility
/// check even 1 024 cycles apart: the arms creep (1 µrad per cycle at the 1 mrad/s they report)
/// and the contact force runs through 0 .. 25.5 N in steps of 0.1 N.
fn creeping_set(k: u32, t_us: u32) -> [RawFrame; 4] {
    let q = 0.3 + (k % 4096) as f32 * 1e-6;
    let js = |arm| JointState {
        arm,
        q_rad: [q, -q],
        qd_rad_s: [1e-3, -1e-3],
        qm_rad: [q + 0.01, -q - 0.01],
        qmd_rad_s: [1e-3, -1e-3],
    };
    let f = Forces {
        fe_n: [10.0, 0.0, -10.0, 0.0],
        lambda_n: creeping_lambda_n(k),
    };
    encode_sensor_set(k, t_us, &[js(Arm::Arm1), js(Arm::Arm2)], &f).map(|e| e.frame)
}

/// Equal within half the force resolution (1 mN); creeping forces of different cycles differ
/// by at least 10 mN.
fn same_n(a: f32, b: f32) -> bool {
    (a - b).abs() < 5e-4
}

fn creeping_lambda_n(k: u32) -> f32 {
    (k % 256) as f32 * 0.1 + (k / 256 % 8) as f32 * 0.01
}

impl Rig {
    /// A rig in Running whose next cycle is `k` (simulation time k ms), on creeping data.
    fn running_at(k: u32) -> Self {
        let mut r = Self::new(None, 5_000_000);
        r.k = k;
        r.t_us = k.wrapping_mul(1000);
        r.deliver_all(&creeping_set(r.k, r.t_us));
        r.advance();
        assert_eq!(r.node.state(), NodeState::Ready);
        r.command(CommandKind::Start);
        assert_eq!(r.node.state(), NodeState::Running);
        r.creep();
        r
    }
    fn deliver_all(&mut self, frames: &[RawFrame]) {
        for f in frames {
            self.deliver(f);
        }
    }
    /// One genuine cycle on creeping data.
    fn creep(&mut self) {
        self.deliver_all(&creeping_set(self.k, self.t_us));
        self.advance();
    }
    /// The contact force of the law's last step.
    fn last_lambda_n(&self) -> f32 {
        self.node.law().steps.last().expect("a step ran").lambda_n
    }
    /// The link angle q1 of the law's last step.
    fn last_q_rad(&self) -> f32 {
        self.node.law().steps.last().expect("a step ran").q_rad[0]
    }
}

/// Cycle k with the three parts of cycle `old` (k − 256·n: same tag, same alive counters) sent
/// right after `CycleStart(k)` and before the genuine parts: the replays are rejected as
/// `BadCrc`, and the step of cycle k runs on the genuine data. Before the cycle was bound into
/// the CRC they passed E2E and the tag, the law used them and the genuine parts were `Repeated`.
fn replayed_parts_are_rejected_and_the_genuine_ones_used(r: &mut Rig, old: u32) {
    let k = r.k;
    assert_eq!(old as u8, k as u8);
    let steps = r.node.law().steps.len();
    let bad_crc = r.node.counters().rejected(RejectReason::BadCrc);
    let genuine = creeping_set(k, r.t_us);
    let old = creeping_set(old, old.wrapping_mul(1000));
    r.deliver(&genuine[0]);
    r.deliver_all(&old[1..]);
    r.deliver_all(&genuine[1..]);
    r.advance();
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::BadCrc), bad_crc + 3, "{c:?}");
    assert_eq!(c.rejected(RejectReason::Repeated), 0, "{c:?}");
    assert_eq!(r.node.law().steps.len(), steps + 1, "cycle {k} stepped");
    assert!(
        same_n(r.last_lambda_n(), creeping_lambda_n(k)),
        "genuine forces of {k}"
    );
    let q = 0.3 + (k % 4096) as f32 * 1e-6;
    assert!((r.last_q_rad() - q).abs() < 1.5e-6, "genuine joints of {k}");
    assert_eq!(
        r.node.law().steps.last().unwrap().t_us as f32 * 1e-6,
        r.t_us as f32 * 1e-6 - 1e-3
    );
}

#[test]
fn a_sensor_frame_replayed_256_or_512_cycles_late_is_rejected() {
    let mut r = Rig::running_at(2000);
    for back in [256, 512, 256 * 7] {
        let old = r.k - back;
        replayed_parts_are_rejected_and_the_genuine_ones_used(&mut r, old);
        r.creep();
    }
    // Replayed parts that arrive early, while the node is still in the cycle before theirs
    // (where the genuine parts of the next cycle are kept), are rejected too.
    let k = r.k;
    let old = creeping_set(k - 256, 0);
    r.deliver_all(&old[1..]);
    r.creep();
    assert!(same_n(r.last_lambda_n(), creeping_lambda_n(k)));
    // A replayed CycleStart in Running does not continue the last one, and it does not take the
    // alive counter of the genuine one that follows.
    let k = r.k;
    let steps = r.node.law().steps.len();
    let old = creeping_set(k - 256, r.t_us.wrapping_sub(256_000));
    r.deliver(&old[0]);
    r.creep();
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::CycleMismatch), 1, "{c:?}");
    assert_eq!(c.rejected(RejectReason::BadCrc), 3 * 3 + 3, "{c:?}");
    assert_eq!(c.rejected_total(), 3 * 3 + 3 + 1, "{c:?}");
    assert_eq!(r.node.law().steps.len(), steps + 1, "cycle {k} stepped");
    assert!(same_n(r.last_lambda_n(), creeping_lambda_n(k)));
    assert_eq!((c.lost_frames, c.incomplete_sets), (0, 0));
    assert_eq!(r.node.state(), NodeState::Running);
}

/// Across the tag's wrap (cycle 255 → 256, where the next cycle's high bits differ from the
/// current one's): parts of cycle 256 that come before `CycleStart(256)` are kept and used,
/// and the parts of cycle 0 (same tag) replayed there are rejected.
#[test]
fn the_cycle_binding_holds_across_the_tag_wrap() {
    let mut r = Rig::running_at(250);
    while r.k < 256 {
        r.creep();
    }
    let steps = r.node.law().steps.len();
    // Cycle 256: its parts first (the node is still in cycle 255), then the replays of cycle 0,
    // then its CycleStart.
    let genuine = creeping_set(256, r.t_us);
    let old = creeping_set(0, 0);
    r.deliver_all(&genuine[1..]);
    r.deliver_all(&old[1..]);
    r.deliver(&genuine[0]);
    r.advance();
    assert_eq!(r.node.law().steps.len(), steps + 1);
    assert!(same_n(r.last_lambda_n(), creeping_lambda_n(256)));
    // Cycle 257..: the replays of cycle 1 after its CycleStart.
    replayed_parts_are_rejected_and_the_genuine_ones_used(&mut r, 1);
    for _ in 0..3 {
        r.creep();
    }
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::BadCrc), 6, "{c:?}");
    assert_eq!(c.rejected_total(), 6, "{c:?}");
    assert_eq!((c.lost_frames, c.incomplete_sets), (0, 0));
    let l: Vec<f32> = r.node.law().steps.iter().map(|m| m.lambda_n).collect();
    let want: Vec<f32> = (251..r.k).map(creeping_lambda_n).collect();
    assert_eq!(l.len(), want.len(), "every cycle stepped once: {l:?}");
    assert!(
        l.iter().zip(&want).all(|(&a, &b)| same_n(a, b)),
        "each on its own forces: {l:?}"
    );
}

/// A node that keeps its cycle across Stop/Start follows a HIL that restarts its cycle (the
/// first CycleStart of the new stream becomes the reference, its set completes one cycle
/// later); parts of the old stream with the same tag are then rejected. After a long gap
/// (watchdog, FaultReset) the first CycleStart is the reference again; parts before it have no
/// known cycle and are rejected (`CycleMismatch`).
#[test]
fn the_cycle_binding_resynchronises_after_stop_start_and_a_long_gap() {
    let mut r = Rig::running_at(3000);
    for _ in 0..5 {
        r.creep();
    }
    r.command(CommandKind::Stop);
    assert_eq!(r.node.state(), NodeState::Ready);
    // The HIL restarts at cycle 8 (time 8 ms).
    let old_k = r.k;
    r.k = 8;
    r.t_us = 8000;
    for _ in 0..3 {
        r.creep();
    }
    // Cycle 8: its CycleStart is out of sequence (the E2E checker resynchronises on it) and
    // its parts, seen from the old cycle, fail their CRC; cycle 9: its CycleStart does not
    // continue the old one and becomes the reference, its parts resynchronise their checkers;
    // cycle 10 completes. (Before the binding: the same two cycles, all four frames of cycle 8
    // `WrongSequence`.)
    let c = r.node.counters();
    assert_eq!(c.rejected(RejectReason::WrongSequence), 1 + 3, "{c:?}");
    assert_eq!(c.rejected(RejectReason::BadCrc), 3, "{c:?}");
    assert_eq!(c.rejected(RejectReason::CycleMismatch), 1, "{c:?}");
    assert!(r.node.synced());
    r.command(CommandKind::Start);
    assert_eq!(r.node.state(), NodeState::Running);
    // A part of the old stream with the current tag: 256·n cycles from the new one.
    let stale = old_k + (r.k.wrapping_sub(old_k) & 0xFF);
    replayed_parts_are_rejected_and_the_genuine_ones_used(&mut r, stale);
    r.creep();
    assert_eq!(r.node.state(), NodeState::Running);
    let total = r.node.counters().rejected_total();
    // A long gap: the watchdog trips, FaultReset forgets the cycle.
    r.wait(300_000);
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
    r.command(CommandKind::FaultReset);
    assert_eq!(r.node.state(), NodeState::Init);
    r.k += 300;
    r.t_us += 300_000;
    let next = creeping_set(r.k, r.t_us);
    r.deliver_all(&next[1..]);
    assert_eq!(
        r.node.counters().rejected(RejectReason::CycleMismatch),
        1 + 3,
        "parts before the first CycleStart"
    );
    r.deliver(&next[0]);
    r.advance();
    r.creep();
    assert_eq!(r.node.state(), NodeState::Ready);
    // Parts replayed from before the gap (same tag, 256 back) are rejected in the new cycle.
    let k = r.k;
    let old = creeping_set(k - 256, 0);
    r.deliver_all(&old[1..]);
    r.creep();
    let c = r.node.counters();
    assert_eq!(c.rejected_total(), total + 3 + 3, "{c:?}");
    assert_eq!(c.rejected(RejectReason::BadCrc), 3 + 3 + 3, "{c:?}");
    assert!(r.node.synced());
}

/// In lockstep the watchdog counts the plant's cycles: a plant that goes on cycling but sends
/// no valid sensor data (here only its CycleStart) trips it within the same five cycles as on
/// the wall clock (plus the tick it is noticed in); the 500 ms grace counts only while the
/// plant is silent altogether (docs/protocol.md, "Lockstep watchdog").
#[test]
fn lockstep_watchdog_trips_in_five_plant_cycles_when_only_cycle_starts_arrive() {
    let mut r = Rig::lockstep();
    r.start();
    let mut cycles = 0;
    while r.node.state() != NodeState::Fault && cycles < 1_000 {
        let [cs, ..] = set(r.k, r.t_us);
        r.deliver(&cs);
        r.advance();
        cycles += 1;
    }
    assert_eq!(r.node.fault(), FaultCode::SensorTimeout);
    assert!(
        cycles <= ctrl_node::DEFAULT_WATCHDOG_CYCLES as usize + 1,
        "tripped after {cycles} plant cycles"
    );
}

/// The grace is what lets a lockstep plant stall: 400 ms of wall time between two cycles (a
/// loaded host, a slow emulator) and the session goes on without a fault.
#[test]
fn lockstep_watchdog_rides_out_a_plant_stall_shorter_than_its_grace() {
    let mut r = Rig::lockstep();
    r.start();
    for _ in 0..10 {
        r.cycle();
    }
    r.wait(400_000);
    for _ in 0..10 {
        r.cycle();
    }
    assert_eq!(r.node.state(), NodeState::Running, "{:?}", r.faults());
}
