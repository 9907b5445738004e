//! Node-level behaviour, including every fault reaction of `docs/protocol.md`, "Fault reactions".

use can_protocol::*;
use ctrl_core::{ArmSample, ControlOutput, Measurement};
use ctrl_node::{ControlLaw, Node, NodeConfig};

/// A control law that records every call and returns a fixed output.
#[derive(Clone, Debug, Default)]
struct Probe {
    steps: Vec<Measurement>,
    resets: u32,
    compensation: bool,
    output: ControlOutput,
    /// When not empty: `output.e_track_m` of step i is `e_track_pattern[i % len]`.
    e_track_pattern: Vec<f32>,
    /// `prepare_arm` calls: (steps taken before it, arm, sample).
    prepared: Vec<(usize, usize, ArmSample)>,
}

impl ControlLaw for Probe {
    fn step(&mut self, m: &Measurement) -> ControlOutput {
        assert!(m
            .q_rad
            .iter()
            .chain(&m.qd_rad_s)
            .chain(&m.qm_rad)
            .chain(&m.qmd_rad_s)
            .chain(&m.fe_n)
            .all(|x| x.is_finite()));
        assert!(m.lambda_n.is_finite());
        if !self.e_track_pattern.is_empty() {
            let p = &self.e_track_pattern;
            self.output.e_track_m = p[self.steps.len() % p.len()];
        }
        self.steps.push(*m);
        self.output
    }
    fn prepare_arm(&mut self, arm: usize, sample: &ArmSample, _t_us: u64) {
        self.prepared.push((self.steps.len(), arm, *sample));
    }
    fn reset(&mut self) {
        self.resets += 1;
    }
    fn set_compensation(&mut self, on: bool) {
        self.compensation = on;
    }
    fn compensation(&self) -> bool {
        self.compensation
    }
    fn adaptive_gains(&self) -> [f32; 3] {
        [0.5, 0.25, 0.125]
    }
}

const U: [f32; 4] = [1.5, -2.0, 3.25, -4.0];

fn probe() -> Probe {
    let mut p = Probe {
        compensation: true,
        ..Default::default()
    };
    p.output.u_nm = U;
    p.output.telemetry.e_m = 1e-4;
    p
}

/// The HIL side of the test: sends the sensor frames of cycle k with alive counter k mod 256.
struct Hil {
    node: Node<Probe>,
    k: u32,
    now_us: u64,
    cmd: TxCounter,
    /// Frames the node sent, with the cycle during which it sent them.
    out: Vec<(u32, Decoded)>,
}

fn joint(arm: Arm, k: u32) -> JointState {
    let q = 0.3 + k as f32 * 1e-4;
    JointState {
        arm,
        q_rad: [q, -q],
        qd_rad_s: [0.1, -0.1],
        qm_rad: [q + 0.01, -q - 0.01],
        qmd_rad_s: [0.1, -0.1],
    }
}

/// The HIL's sensor frames of cycle k, built by the protocol's own helper (tag = k mod 256).
fn sensor_frames(k: u32) -> [RawFrame; 4] {
    let forces = Forces {
        fe_n: [10.0, 0.0, -10.0, 0.0],
        lambda_n: 10.0,
    };
    encode_sensor_set(
        k,
        k * 1000,
        &[joint(Arm::Arm1, k), joint(Arm::Arm2, k)],
        &forces,
    )
    .map(|e| e.frame)
}

impl Hil {
    fn new() -> Self {
        Self::with(NodeConfig::default())
    }
    fn with(cfg: NodeConfig) -> Self {
        let mut h = Self {
            node: Node::new(cfg, probe()),
            k: 1000,
            now_us: 5_000_000,
            cmd: TxCounter::new(),
            out: vec![],
        };
        h.tick();
        h.out.clear();
        h
    }
    fn tick(&mut self) {
        let (k, mut buf) = (self.k, vec![]);
        self.node.tick(self.now_us, &mut |f| buf.push(f));
        self.out.extend(
            buf.into_iter()
                .map(|f| (k, Message::decode(&f).expect("node frames decode"))),
        );
    }
    fn send(&mut self, f: &RawFrame) {
        let (k, mut buf) = (self.k, vec![]);
        self.node.on_frame(f, &mut |f| buf.push(f));
        self.out.extend(
            buf.into_iter()
                .map(|f| (k, Message::decode(&f).expect("node frames decode"))),
        );
    }
    /// One cycle: tick, then the frames (default: all four sensor frames), then advance.
    fn cycle_with(&mut self, edit: impl FnOnce(u32, &mut Vec<RawFrame>)) {
        self.tick();
        let mut frames = sensor_frames(self.k).to_vec();
        edit(self.k, &mut frames);
        for f in &frames {
            self.send(f);
        }
        self.k += 1;
        self.now_us += 1000;
    }
    fn cycle(&mut self) {
        self.cycle_with(|_, _| {});
    }
    fn silent_cycle(&mut self) {
        self.tick();
        self.k += 1;
        self.now_us += 1000;
    }
    fn command(&mut self, c: CommandKind) {
        let f = Message::Command(Command { command: c })
            .encode(self.cmd.next_counter())
            .frame;
        self.send(&f);
    }
    fn running() -> Self {
        let mut h = Self::new();
        h.cycle();
        assert_eq!(h.node.state(), NodeState::Ready);
        h.command(CommandKind::Start);
        assert_eq!(h.node.state(), NodeState::Running);
        h.cycle();
        h
    }
    fn sent(&self, kind: FrameKind) -> Vec<(u32, Message)> {
        self.out
            .iter()
            .filter(|(_, d)| d.message.kind() == kind)
            .map(|(k, d)| (*k, d.message))
            .collect()
    }
    fn torque_cmds(&self) -> Vec<TorqueCmd> {
        self.sent(FrameKind::TorqueCmd)
            .into_iter()
            .map(|(_, m)| match m {
                Message::TorqueCmd(t) => t,
                _ => unreachable!(),
            })
            .collect()
    }
    fn steps(&self) -> usize {
        self.node.law().steps.len()
    }
}

/// The frame of cycle `k` with its bytes edited and the CRC recomputed (bad values, good CRC).
fn tampered(f: &RawFrame, k: u32, edit: impl FnOnce(&mut [u8])) -> RawFrame {
    let mut d = f.data().to_vec();
    edit(&mut d);
    let def = FrameKind::from_id(f.id()).unwrap().def();
    can_protocol::frames::seal_in_cycle(def, &mut d, k);
    RawFrame::new(f.id(), &d).unwrap()
}

#[test]
fn normal_operation_and_schedule() {
    let mut h = Hil::new();
    assert_eq!(h.node.state(), NodeState::Init);
    h.cycle();
    assert_eq!(h.node.state(), NodeState::Ready);
    assert_eq!(
        h.torque_cmds().last().unwrap().u_nm,
        [0.0; 4],
        "safe torque while Ready"
    );
    assert_eq!(h.steps(), 0, "no control law outside Running");
    h.command(CommandKind::Start);
    assert_eq!(h.node.law().resets, 1);
    h.out.clear();
    for _ in 0..200 {
        h.cycle();
    }
    assert_eq!(h.steps(), 200);
    let cmds = h.torque_cmds();
    assert_eq!(cmds.len(), 200);
    for (i, c) in cmds.iter().enumerate() {
        assert_eq!(c.cycle, 1001 + i as u32, "TorqueCmd answers its cycle");
        assert_eq!(c.u_nm, U);
    }
    assert_eq!(h.node.torque_nm(), U);
    // Telemetry on even cycles, heartbeat at k % 100 == 3, status at k % 100 == 5.
    let tel = h.sent(FrameKind::Telemetry);
    assert_eq!(tel.len(), 100);
    assert!(tel.iter().all(|(k, _)| k % 2 == 0));
    let hb: Vec<u32> = h
        .sent(FrameKind::HeartbeatCtrl)
        .iter()
        .map(|(k, _)| *k)
        .collect();
    assert_eq!(hb, vec![1003, 1103]);
    let st = h.sent(FrameKind::Status);
    assert_eq!(
        st.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
        vec![1005, 1105]
    );
    let Message::Status(s) = st[0].1 else {
        unreachable!()
    };
    assert_eq!(
        (s.state, s.fault, s.synced, s.compensation_on),
        (NodeState::Running, FaultCode::None, true, true)
    );
    assert_eq!(s.gains, [0.5, 0.25, 0.125]);
    // At most one slotted frame per cycle (the bus-load budget's assumption).
    for k in 1001..1201 {
        let n = h
            .out
            .iter()
            .filter(|(kk, d)| {
                *kk == k
                    && matches!(
                        d.message.kind(),
                        FrameKind::Telemetry | FrameKind::HeartbeatCtrl | FrameKind::Status
                    )
            })
            .count();
        assert!(n <= 1, "cycle {k}: {n} slotted frames");
    }
    // Measurement mapping reached the law.
    let m = h.node.last_measurement().unwrap();
    assert!(
        (m.q_rad[0] - joint(Arm::Arm1, 1200).q_rad[0]).abs() <= 1e-6,
        "{}",
        m.q_rad[0]
    );
    assert_eq!(m.t_us, 1_200_000);
    // Stop: safe torque at once.
    h.command(CommandKind::Stop);
    assert_eq!(h.node.state(), NodeState::Ready);
    assert_eq!(h.node.torque_nm(), [0.0; 4]);
    h.cycle();
    assert_eq!(h.torque_cmds().last().unwrap().u_nm, [0.0; 4]);
    assert_eq!(h.steps(), 200);
    assert_eq!(h.node.counters().rejected_total(), 0);
}

#[test]
fn joint_states_before_the_completing_frame_are_handed_to_the_law_ahead_of_its_step() {
    // Arm `arm`'s part of the measurement of step `i` (the decoded, quantised sample).
    let sample = |h: &Hil, i: usize, arm: usize| {
        let m = &h.node.law().steps[i];
        let pick = |v: &[f32; 4]| [v[2 * arm], v[2 * arm + 1]];
        ArmSample {
            q_rad: pick(&m.q_rad),
            qd_rad_s: pick(&m.qd_rad_s),
            qm_rad: pick(&m.qm_rad),
            qmd_rad_s: pick(&m.qmd_rad_s),
        }
    };
    // Ready: no step, so nothing to prepare.
    let mut h = Hil::new();
    h.cycle();
    assert_eq!(h.node.state(), NodeState::Ready);
    assert!(h.node.law().prepared.is_empty());
    // Running, frames in the HIL's order (CycleStart, arm 1, arm 2, Forces): both arms
    // prepared, with the samples that step then gets, before that step.
    let mut h = Hil::running();
    let (i, n) = (h.steps(), h.node.law().prepared.len());
    h.cycle();
    assert_eq!(h.steps(), i + 1);
    assert_eq!(
        h.node.law().prepared[n..],
        [(i, 0, sample(&h, i, 0)), (i, 1, sample(&h, i, 1))]
    );
    // Forces before arm 2: arm 2's frame completes the set and runs the step itself, so only
    // arm 1 is prepared.
    let (i, n) = (h.steps(), h.node.law().prepared.len());
    h.cycle_with(|_, f| f.swap(2, 3));
    assert_eq!(h.steps(), i + 1);
    assert_eq!(h.node.law().prepared[n..], [(i, 0, sample(&h, i, 0))]);
}

#[test]
fn watchdog_safe_torque_fault_frame_latched() {
    let n = 5;
    let mut h = Hil::with(NodeConfig {
        watchdog_cycles: n,
        ..Default::default()
    });
    h.cycle();
    h.command(CommandKind::Start);
    for _ in 0..10 {
        h.cycle();
    }
    let steps = h.steps();
    assert_eq!(h.node.torque_nm(), U);
    let last_cycle = h.k - 1;
    h.out.clear();
    // Sensor frames stop. Cycles 1..=n without data are tolerated.
    for i in 1..=n {
        h.silent_cycle();
        assert_eq!(
            h.node.state(),
            NodeState::Running,
            "still running after {i} silent cycles"
        );
    }
    assert!(h.sent(FrameKind::Fault).is_empty());
    // The tick after n missing cycles trips the watchdog: safe torque and a Fault frame at once.
    h.silent_cycle();
    assert_eq!(
        (h.node.state(), h.node.fault()),
        (NodeState::Fault, FaultCode::SensorTimeout)
    );
    assert_eq!(h.node.torque_nm(), [0.0; 4]);
    let faults = h.sent(FrameKind::Fault);
    assert_eq!(faults.len(), 1);
    assert_eq!(
        faults[0].1,
        Message::Fault(Fault {
            code: FaultCode::SensorTimeout,
            cycle: last_cycle
        })
    );
    assert_eq!(
        faults[0].0,
        last_cycle + n + 1,
        "within n + 1 cycles of the last valid set"
    );
    // Latched: data comes back, torque stays zero and the law is not called.
    for _ in 0..20 {
        h.cycle();
    }
    assert_eq!(h.node.state(), NodeState::Fault);
    assert!(h.torque_cmds().iter().all(|c| c.u_nm == [0.0; 4]));
    assert_eq!(
        h.steps(),
        steps,
        "no motion afterwards: the control law is not called"
    );
    assert_eq!(
        h.sent(FrameKind::Fault).len(),
        1,
        "one Fault frame per fault"
    );
    h.command(CommandKind::Start);
    assert_eq!(
        h.node.state(),
        NodeState::Fault,
        "start does not clear a fault"
    );
    assert_eq!(h.node.counters().rejected(RejectReason::CommandRejected), 1);
    // Fault reset → Init → (data) Ready → Start → Running.
    h.command(CommandKind::FaultReset);
    assert_eq!(
        (h.node.state(), h.node.fault()),
        (NodeState::Init, FaultCode::None)
    );
    h.cycle();
    assert_eq!(h.node.state(), NodeState::Ready);
    h.command(CommandKind::Start);
    h.cycle();
    assert_eq!(h.node.state(), NodeState::Running);
    assert_eq!(h.steps(), steps + 1);
}

#[test]
fn watchdog_trips_on_invalid_data_too_and_in_ready() {
    // Frames keep coming but every joint state is corrupted: no valid set → watchdog.
    let mut h = Hil::running();
    for _ in 0..7 {
        h.cycle_with(|_, f| {
            let mut d = f[1].data().to_vec();
            d[3] ^= 1;
            f[1] = RawFrame::new(f[1].id(), &d).unwrap();
        });
    }
    assert_eq!(h.node.fault(), FaultCode::SensorTimeout);
    assert_eq!(h.node.counters().rejected(RejectReason::BadCrc), 7);
    // In Ready the watchdog is armed too (torque is already zero there).
    let mut h = Hil::new();
    h.cycle();
    for _ in 0..7 {
        h.silent_cycle();
    }
    assert_eq!(h.node.state(), NodeState::Fault);
}

/// Run one bad cycle in Running and check: rejected with `reason`, no control step for it,
/// the measurement the law saw last is unchanged, and the node recovers next cycle.
fn rejected_cycle(reason: RejectReason, edit: impl FnOnce(u32, &mut Vec<RawFrame>)) -> Hil {
    let mut h = Hil::running();
    let steps = h.steps();
    let before = *h.node.last_measurement().unwrap();
    let cmds = h.torque_cmds().len();
    h.cycle_with(edit);
    assert_eq!(
        h.node.counters().rejected(reason),
        1,
        "{reason:?} counted: {:?}",
        h.node.counters()
    );
    assert_eq!(h.node.counters().last_reject, Some(reason));
    assert_eq!(
        h.steps(),
        steps,
        "{reason:?}: the control law is not called"
    );
    assert_eq!(*h.node.last_measurement().unwrap(), before);
    assert_eq!(
        h.torque_cmds().len(),
        cmds,
        "no TorqueCmd for an incomplete cycle"
    );
    h.cycle();
    assert_eq!(h.steps(), steps + 1, "recovers on the next cycle");
    assert_eq!(h.node.state(), NodeState::Running);
    h
}

#[test]
fn corrupted_crc_is_rejected() {
    let h = rejected_cycle(RejectReason::BadCrc, |_, f| {
        let mut d = f[2].data().to_vec();
        d[10] ^= 0x40;
        f[2] = RawFrame::new(f[2].id(), &d).unwrap();
    });
    // The corrupted frame did not advance the checker: the next one reports one lost frame.
    assert_eq!(h.node.counters().lost_frames, 1);
}

#[test]
fn repeated_counter_is_rejected() {
    let mut h = Hil::running();
    let steps = h.steps();
    h.cycle_with(|_, f| {
        let dup = f[1];
        f.insert(2, dup);
    });
    assert_eq!(h.node.counters().rejected(RejectReason::Repeated), 1);
    assert_eq!(h.steps(), steps + 1, "the cycle itself still runs once");
    // A stale joint state re-sent with its old counter in the next cycle is rejected too.
    let old = sensor_frames(h.k - 1)[1];
    rejected_cycle_on(&mut h, RejectReason::Repeated, move |_, f| f[1] = old);
}

fn rejected_cycle_on(
    h: &mut Hil,
    reason: RejectReason,
    edit: impl FnOnce(u32, &mut Vec<RawFrame>),
) {
    let steps = h.steps();
    let before = h.node.counters().rejected(reason);
    h.cycle_with(edit);
    assert_eq!(
        h.node.counters().rejected(reason),
        before + 1,
        "{reason:?}: {:?}",
        h.node.counters()
    );
    assert_eq!(
        h.steps(),
        steps,
        "{reason:?}: the control law is not called"
    );
}

#[test]
fn lost_frame_skips_the_cycle_and_is_counted() {
    let mut h = Hil::running();
    let steps = h.steps();
    h.cycle_with(|_, f| {
        f.remove(3);
    });
    assert_eq!(h.steps(), steps, "incomplete set: no control step");
    h.cycle();
    let c = h.node.counters();
    assert_eq!((c.lost_frames, c.incomplete_sets), (1, 1));
    assert_eq!(h.steps(), steps + 1);
    assert_eq!(
        c.rejected_total(),
        0,
        "a lost frame is counted as lost, nothing was rejected"
    );
}

#[test]
fn nan_signal_is_rejected() {
    rejected_cycle(RejectReason::InvalidSignal, |k, f| {
        let mut js = joint(Arm::Arm1, k);
        js.qd_rad_s[1] = f32::NAN;
        f[1] = Message::JointState(js).encode_in_cycle(k).frame;
    });
}

#[test]
fn out_of_range_signal_is_rejected() {
    rejected_cycle(RejectReason::OutOfRange, |k, f| {
        let lambda = FrameKind::Forces.def().signals[6];
        f[3] = tampered(&f[3], k, |d| lambda.write_raw(d, 1_000_001));
    });
}

#[test]
fn wrong_length_is_rejected() {
    rejected_cycle(RejectReason::WrongLength, |_, f| {
        f[1] = RawFrame::new(f[1].id(), &f[1].data()[..20]).unwrap();
    });
}

#[test]
fn unknown_and_unexpected_ids_are_rejected() {
    let mut h = Hil::running();
    let steps = h.steps();
    h.cycle_with(|k, f| {
        f.push(RawFrame::new(StandardId::new(0x7FF).unwrap(), &[0; 8]).unwrap());
        f.push(
            Message::TorqueCmd(TorqueCmd {
                cycle: k,
                u_nm: [100.0; 4],
            })
            .encode(0)
            .frame,
        );
    });
    let c = h.node.counters();
    assert_eq!(c.rejected(RejectReason::UnknownId), 1);
    assert_eq!(c.rejected(RejectReason::UnexpectedFrame), 1);
    assert_eq!(h.steps(), steps + 1);
    // An unknown id instead of a sensor frame: that cycle does not run.
    rejected_cycle_on(&mut h, RejectReason::UnknownId, |_, f| {
        f[2] = RawFrame::new(StandardId::new(0x555).unwrap(), f[2].data()).unwrap()
    });
}

#[test]
fn delayed_frame_from_an_older_cycle_is_rejected() {
    let mut h = Hil::running();
    // Cycle k's forces are held back and delivered in cycle k + 2 (after that cycle's own).
    let k = h.k;
    let late = sensor_frames(k)[3];
    h.cycle_with(|_, f| {
        f.remove(3);
    });
    h.cycle();
    let steps = h.steps();
    h.cycle_with(|_, f| f.push(late));
    assert_eq!(h.node.counters().rejected(RejectReason::WrongSequence), 1);
    assert_eq!(h.steps(), steps + 1);
    // Frames of the right sequence but the wrong cycle (HIL bug) are a cycle mismatch.
    let mut h = Hil::running();
    rejected_cycle_on(&mut h, RejectReason::CycleMismatch, |k, f| {
        let wrong = Message::CycleStart(CycleStart {
            cycle: k + 7,
            sim_time_us: 0,
        })
        .encode(k as u8)
        .frame;
        f[0] = wrong;
    });
}

#[test]
fn invalid_control_output_is_a_fault() {
    let mut h = Hil::running();
    h.node = {
        let mut p = probe();
        p.output.u_nm[2] = f32::NAN;
        Node::new(NodeConfig::default(), p)
    };
    h.out.clear();
    h.cycle();
    h.command(CommandKind::Start);
    h.cycle();
    assert_eq!(
        (h.node.state(), h.node.fault()),
        (NodeState::Fault, FaultCode::ControlOutputInvalid)
    );
    assert_eq!(h.node.torque_nm(), [0.0; 4]);
    assert_eq!(
        h.torque_cmds().last().unwrap().u_nm,
        [0.0; 4],
        "the cycle is answered with safe torque"
    );
    assert_eq!(h.sent(FrameKind::Fault).len(), 1);
    assert!(h.sent(FrameKind::Telemetry).is_empty());
    assert!(
        h.node.last_output().is_none(),
        "an invalid output is never the last used one"
    );
}

#[test]
fn last_output_is_the_laws_valid_output() {
    let mut h = Hil::running();
    let mut p = probe();
    p.output.u_nm = [1.0, -2.0, 3.0, -4.0];
    p.output.w_d_nm = [5.0; 4];
    let expected = p.output;
    h.node = Node::new(NodeConfig::default(), p);
    h.cycle();
    h.command(CommandKind::Start);
    for _ in 0..3 {
        h.cycle();
        assert_eq!(h.node.last_output(), Some(&expected));
    }
}

#[test]
fn limit_is_a_status_not_a_fault() {
    let mut h = Hil::running();
    let mut p = probe();
    p.output.u_nm = [900.0, 0.0, 0.0, 0.0];
    p.output.torque_limited = false;
    h.node = Node::new(NodeConfig::default(), p);
    h.cycle();
    h.command(CommandKind::Start);
    while h.k % 100 != 6 {
        h.cycle();
    }
    assert_eq!(h.node.state(), NodeState::Running);
    assert_eq!(
        h.node.torque_nm()[0],
        500.0,
        "clamped to the TorqueCmd range"
    );
    let Some((_, Message::Status(s))) = h.sent(FrameKind::Status).last().copied() else {
        panic!()
    };
    assert!(s.torque_limited);
    assert_eq!(s.fault, FaultCode::None);
}

#[test]
fn commands_and_duplicates() {
    let mut h = Hil::new();
    h.command(CommandKind::Start);
    assert_eq!(
        h.node.counters().rejected(RejectReason::CommandRejected),
        1,
        "start in Init"
    );
    h.cycle();
    let start = Message::Command(Command {
        command: CommandKind::Start,
    })
    .encode(h.cmd.next_counter())
    .frame;
    h.send(&start);
    h.command(CommandKind::Stop);
    // A duplicated (replayed) Start is not executed again.
    h.send(&start);
    assert_eq!(h.node.state(), NodeState::Ready);
    assert_eq!(h.node.law().resets, 1);
    assert!(
        h.node.counters().rejected(RejectReason::WrongSequence)
            + h.node.counters().rejected(RejectReason::Repeated)
            >= 1
    );
    h.command(CommandKind::CompensationOff);
    assert!(!h.node.law().compensation);
    h.command(CommandKind::CompensationOn);
    assert!(h.node.law().compensation);
}

#[test]
fn heartbeat_and_status_on_time_without_data() {
    let mut h = Hil::new();
    h.out.clear();
    for _ in 0..250 {
        h.silent_cycle();
    }
    // First pair at the start (before the clear), then every 100 ms.
    assert_eq!(h.sent(FrameKind::HeartbeatCtrl).len(), 2);
    assert_eq!(h.sent(FrameKind::Status).len(), 2);
    let Some((_, Message::Heartbeat(hb))) = h.sent(FrameKind::HeartbeatCtrl).last().copied() else {
        panic!()
    };
    assert_eq!((hb.state, hb.count), (NodeState::Init, 2));
    assert!(h.torque_cmds().is_empty());
}

#[test]
fn hil_heartbeat_is_tracked() {
    let mut h = Hil::new();
    let f = Message::Heartbeat(Heartbeat {
        sender: Sender::Hil,
        state: NodeState::Running,
        count: 1,
    })
    .encode(0)
    .frame;
    h.send(&f);
    assert_eq!(h.node.hil_state(), Some(NodeState::Running));
}

#[test]
fn real_controller_runs_in_the_node() {
    let mut node = Node::with_controller(
        NodeConfig::default(),
        ctrl_core::ControllerConfig::default(),
    );
    let mut out = vec![];
    let mut sink = |f: RawFrame| out.push(f);
    node.tick(0, &mut sink);
    for f in sensor_frames(0) {
        node.on_frame(&f, &mut sink);
    }
    let start = Message::Command(Command {
        command: CommandKind::Start,
    })
    .encode(0)
    .frame;
    node.on_frame(&start, &mut sink);
    for k in 1..50u32 {
        node.tick(k as u64 * 1000, &mut sink);
        for f in sensor_frames(k) {
            node.on_frame(&f, &mut sink);
        }
    }
    assert_eq!(node.counters().control_steps, 49);
    assert!(node.torque_nm().iter().all(|u| u.is_finite()));
    assert_ne!(node.state(), NodeState::Init);
}

#[test]
fn timestamped_frames_keep_the_watchdog_quiet_between_rare_ticks() {
    // A transport that delivers frames with their receive time and ticks rarely.
    let mut node = Node::new(NodeConfig::default(), probe());
    let mut sink = |_: RawFrame| {};
    node.tick(0, &mut sink);
    for k in 0..20u32 {
        for f in sensor_frames(k) {
            node.on_frame_at(&f, k as u64 * 1000, &mut sink);
        }
    }
    node.tick(19_500, &mut sink);
    assert_eq!(
        node.state(),
        NodeState::Ready,
        "sets were stamped with their own time"
    );
    // With plain on_frame and the same rare tick the sets carry the old time: early trip.
    let mut node = Node::new(NodeConfig::default(), probe());
    node.tick(0, &mut sink);
    for k in 0..20u32 {
        for f in sensor_frames(k) {
            node.on_frame(&f, &mut sink);
        }
    }
    node.tick(19_500, &mut sink);
    assert_eq!(node.state(), NodeState::Fault);
}

/// `on_frame` = `receive` + `send_deferred`: split the same way (as the firmware does), or with
/// `send_deferred` left to the next call (which sends what is deferred first), the node sends
/// the same frames in the same order, and `receive` queues only up to `TorqueCmd`.
#[test]
fn split_calls_send_the_same_frames_in_the_same_order() {
    let mut out: [Vec<RawFrame>; 3] = Default::default();
    let mut nodes: [Node<Probe>; 3] =
        core::array::from_fn(|_| Node::new(NodeConfig::default(), probe()));
    let mut cmd = TxCounter::new();
    for k in 1000..1040u32 {
        let now = 5_000_000 + u64::from(k) * 1000;
        let mut frames = sensor_frames(k).to_vec();
        if k == 1002 {
            let c = Message::Command(Command {
                command: CommandKind::Start,
            });
            frames.insert(0, c.encode(cmd.next_counter()).frame);
        }
        for (i, (node, out)) in nodes.iter_mut().zip(&mut out).enumerate() {
            node.tick(now, &mut |f| out.push(f));
            for f in &frames {
                match i {
                    0 => node.on_frame(f, &mut |f| out.push(f)),
                    1 => {
                        let before = out.len();
                        if node.receive(f, &mut |f| out.push(f)) {
                            let last = out.last().unwrap();
                            assert_eq!(FrameView::new(last).unwrap().kind(), FrameKind::TorqueCmd);
                            assert!(out[before..out.len() - 1]
                                .iter()
                                .all(|f| FrameView::new(f).unwrap().kind() == FrameKind::Fault));
                        }
                        node.send_deferred(&mut |f| out.push(f));
                    }
                    _ => {
                        node.receive(f, &mut |f| out.push(f));
                    }
                }
            }
        }
    }
    nodes[2].send_deferred(&mut |f| out[2].push(f));
    assert!(nodes[0].control_steps() > 30);
    let kinds = |v: &[RawFrame]| -> Vec<FrameKind> {
        v.iter()
            .map(|f| FrameView::new(f).unwrap().kind())
            .collect()
    };
    assert!(kinds(&out[0]).contains(&FrameKind::Telemetry));
    assert!(kinds(&out[0]).contains(&FrameKind::Status));
    assert_eq!(out[1], out[0]);
    assert_eq!(out[2], out[0]);
}

/// A second `tick` at the same time, with no other node call in between, does nothing (the
/// firmware's idle loop relies on it to skip such ticks): through start-up, running, the
/// watchdog trip and the timed heartbeat/status of a silent bus.
#[test]
fn tick_is_idempotent_at_a_fixed_time() {
    let mut h = Hil::running();
    for _ in 0..5 {
        h.cycle();
    }
    for i in 0..400u64 {
        let now = h.now_us + i * 500;
        let mut first = vec![];
        h.node.tick(now, &mut |f| first.push(f));
        let before = (h.node.state(), h.node.counters(), h.node.synced());
        let mut second = vec![];
        h.node.tick(now, &mut |f| second.push(f));
        assert!(second.is_empty(), "at {now}: {second:?} after {first:?}");
        assert_eq!((h.node.state(), h.node.counters(), h.node.synced()), before);
    }
    assert_eq!(h.node.fault(), FaultCode::SensorTimeout);
}

/// The sensor frames of cycle k with arm 1's elbow straight (q_12 = 0: its Jacobian is singular).
/// Arm 1's elbow `elbow_rad` from straight (0: singular), at rest.
fn elbow_frames(k: u32, elbow_rad: f32) -> [RawFrame; 4] {
    let forces = Forces {
        fe_n: [10.0, 0.0, -10.0, 0.0],
        lambda_n: 10.0,
    };
    let straight = JointState {
        arm: Arm::Arm1,
        q_rad: [0.3, elbow_rad],
        qd_rad_s: [0.0, 0.0],
        qm_rad: [0.31, elbow_rad + 0.01],
        qmd_rad_s: [0.0, 0.0],
    };
    encode_sensor_set(k, k * 1000, &[straight, joint(Arm::Arm2, k)], &forces).map(|e| e.frame)
}

fn singular_frames(k: u32) -> [RawFrame; 4] {
    elbow_frames(k, 0.0)
}

/// 4 mrad from straight: regular, and close enough that the elbow can reach straight within a
/// cycle (the node rejects a larger one-cycle jump as implausible).
fn near_singular_frames(k: u32) -> [RawFrame; 4] {
    elbow_frames(k, 0.004)
}

/// A singular pose is a latched ModelSingular fault with zero torque, never a zero TorqueCmd in
/// Running: the real controller in the node, its singular-Jacobian branch.
#[test]
fn singular_pose_latches_a_model_fault_not_a_silent_zero_torque() {
    let mut node = Node::with_controller(
        NodeConfig::default(),
        ctrl_core::ControllerConfig::default(),
    );
    let mut out = vec![];
    node.tick(0, &mut |f| out.push(f));
    for f in near_singular_frames(0) {
        node.on_frame(&f, &mut |f| out.push(f));
    }
    let start = Message::Command(Command {
        command: CommandKind::Start,
    })
    .encode(0)
    .frame;
    node.on_frame(&start, &mut |f| out.push(f));
    for k in 1..5u32 {
        node.tick(k as u64 * 1000, &mut |f| out.push(f));
        for f in near_singular_frames(k) {
            node.on_frame(&f, &mut |f| out.push(f));
        }
    }
    assert_eq!(node.state(), NodeState::Running);
    out.clear();
    for k in 5..20u32 {
        node.tick(k as u64 * 1000, &mut |f| out.push(f));
        for f in singular_frames(k) {
            node.on_frame(&f, &mut |f| out.push(f));
        }
    }
    assert_eq!(
        (node.state(), node.fault()),
        (NodeState::Fault, FaultCode::ModelSingular)
    );
    assert_eq!(node.torque_nm(), [0.0; 4]);
    let msgs: Vec<Message> = out
        .iter()
        .map(|f| Message::decode(f).unwrap().message)
        .collect();
    // The Fault frame comes before the (zero) TorqueCmd of the singular cycle, and names it.
    assert_eq!(
        msgs[0],
        Message::Fault(Fault {
            code: FaultCode::ModelSingular,
            cycle: 5
        })
    );
    assert!(
        matches!(msgs[1], Message::TorqueCmd(TorqueCmd { cycle: 5, u_nm }) if u_nm == [0.0; 4])
    );
    assert_eq!(
        msgs.iter()
            .filter(|m| matches!(m, Message::Fault(_)))
            .count(),
        1,
        "latched: one Fault frame"
    );
    assert_eq!(node.counters().supervisor_trips, 1);
    // Latched until FaultReset, also when the pose is regular again.
    for k in 20..30u32 {
        node.tick(k as u64 * 1000, &mut |f| out.push(f));
        for f in sensor_frames(k) {
            node.on_frame(&f, &mut |f| out.push(f));
        }
    }
    assert_eq!(node.fault(), FaultCode::ModelSingular);
    // The Status frames report the trip and the latched code.
    let status = out
        .iter()
        .rev()
        .find_map(|f| match Message::decode(f).unwrap().message {
            Message::Status(s) => Some(s),
            _ => None,
        })
        .expect("a status frame");
    assert_eq!(
        (status.state, status.fault, status.supervisor_trips),
        (NodeState::Fault, FaultCode::ModelSingular, 1)
    );
}

/// A node whose probe law reports `edit`ed outputs and measurements, with a short supervisor.
fn supervised(edit: impl FnOnce(&mut Probe)) -> Hil {
    let cfg = NodeConfig {
        supervisor: ctrl_node::SupervisorConfig {
            pos_err_time_s: 0.010, // 10 cycles
            ..Default::default()
        },
        ..Default::default()
    };
    let mut h = Hil::with(cfg);
    let mut p = probe();
    edit(&mut p);
    h.node = Node::new(cfg, p);
    h.cycle();
    h.command(CommandKind::Start);
    h
}

/// Diverging tracking error: N − 1 cycles beyond the bound run on, the N-th latches
/// TrackingDiverged (after its TorqueCmd went out), the next cycle's torque is zero, the fault
/// is latched until FaultReset and counted in Status.
#[test]
fn diverging_tracking_error_trips_after_its_time_and_zeroes_the_next_torque() {
    let mut h = supervised(|p| p.output.e_track_m = 0.05);
    let n = 10;
    for i in 1..n {
        h.cycle();
        assert_eq!(h.node.state(), NodeState::Running, "cycle {i} of {n}");
    }
    assert!(h.sent(FrameKind::Fault).is_empty());
    let k_trip = h.k;
    h.cycle();
    assert_eq!(
        (h.node.state(), h.node.fault()),
        (NodeState::Fault, FaultCode::TrackingDiverged)
    );
    assert_eq!(
        h.node.torque_nm(),
        [0.0; 4],
        "torque in force zeroed at the trip"
    );
    let faults = h.sent(FrameKind::Fault);
    assert_eq!(
        faults,
        vec![(
            k_trip,
            Message::Fault(Fault {
                code: FaultCode::TrackingDiverged,
                cycle: k_trip
            })
        )]
    );
    // The tripping cycle's TorqueCmd had already gone out; from the next one on: zero.
    let cmds = h.torque_cmds();
    assert_eq!(cmds.last().unwrap().u_nm, U);
    let steps = h.steps();
    for _ in 0..150 {
        h.cycle();
    }
    let cmds = h.torque_cmds();
    let after: Vec<_> = cmds.iter().filter(|c| c.cycle > k_trip).collect();
    assert_eq!(after.len(), 150);
    assert!(after.iter().all(|c| c.u_nm == [0.0; 4]));
    assert_eq!(h.steps(), steps, "the law is not called in Fault");
    assert_eq!(h.sent(FrameKind::Fault).len(), 1);
    let Some((_, Message::Status(s))) = h.sent(FrameKind::Status).last().copied() else {
        panic!("no status")
    };
    assert_eq!(
        (s.state, s.fault, s.supervisor_trips),
        (NodeState::Fault, FaultCode::TrackingDiverged, 1)
    );
    // FaultReset → Init → Ready → Start: the timers start from zero again.
    h.command(CommandKind::FaultReset);
    h.cycle();
    h.command(CommandKind::Start);
    for _ in 1..n {
        h.cycle();
    }
    assert_eq!(h.node.state(), NodeState::Running, "timer was reset");
    h.cycle();
    assert_eq!(h.node.fault(), FaultCode::TrackingDiverged);
    assert_eq!(h.node.counters().supervisor_trips, 2);
}

/// Recovery inside the bound resets the timer: an error beyond the bound for N − 1 cycles out
/// of every N never trips.
#[test]
fn tracking_error_that_recovers_in_time_never_trips() {
    let mut pattern = vec![0.05f32; 9];
    pattern.push(1e-4);
    let mut h = supervised(|p| p.e_track_pattern = pattern);
    for _ in 0..200 {
        h.cycle();
    }
    assert_eq!(h.steps(), 200);
    assert_eq!(h.node.state(), NodeState::Running);
    assert_eq!(h.node.counters().supervisor_trips, 0);
    // The same law with the good step one place later: 10 in a row beyond the bound trip.
    let mut pattern = vec![0.05f32; 10];
    pattern.push(1e-4);
    let mut h = supervised(|p| p.e_track_pattern = pattern);
    for _ in 0..200 {
        h.cycle();
    }
    assert_eq!(h.node.fault(), FaultCode::TrackingDiverged);
}

/// Contact lost, contact-force error and long saturation each latch their own code.
#[test]
fn each_envelope_check_latches_its_code_through_the_node() {
    type Edit = fn(&mut Probe);
    let cases: [(Edit, FaultCode, u32); 3] = [
        (
            |p| p.output.telemetry.e_lambda_n = -25.0,
            FaultCode::ContactForceDiverged,
            (ctrl_node::supervisor::DEFAULT_LAMBDA_ERR_TIME_S * 1000.0).round() as u32,
        ),
        (
            |p| p.output.u_nm = [900.0, 0.0, 0.0, 0.0], // clamped by the TorqueCmd range
            FaultCode::TorqueSaturated,
            (ctrl_node::supervisor::DEFAULT_TORQUE_LIMIT_TIME_S * 1000.0).round() as u32,
        ),
        (
            |p| p.output.torque_limited = true, // the law's own saturation
            FaultCode::TorqueSaturated,
            (ctrl_node::supervisor::DEFAULT_TORQUE_LIMIT_TIME_S * 1000.0).round() as u32,
        ),
    ];
    for (edit, code, n) in cases {
        let mut h = supervised(edit);
        for _ in 1..n {
            h.cycle();
        }
        assert_eq!(h.node.state(), NodeState::Running, "{code:?} before {n}");
        h.cycle();
        assert_eq!(h.node.fault(), code);
    }
}

/// λ below the safe minimum (the measured contact force, not the law's output) trips
/// ContactLost after its time.
#[test]
fn lift_off_latches_contact_lost() {
    let n = (ctrl_node::supervisor::DEFAULT_LAMBDA_LOW_TIME_S * 1000.0).round() as u32;
    let mut h = supervised(|_| {});
    let low = |k: u32| {
        let forces = Forces {
            fe_n: [10.0, 0.0, -10.0, 0.0],
            lambda_n: 0.5,
        };
        encode_sensor_set(
            k,
            k * 1000,
            &[joint(Arm::Arm1, k), joint(Arm::Arm2, k)],
            &forces,
        )
        .map(|e| e.frame)
    };
    for _ in 1..n {
        h.cycle_with(|k, frames| *frames = low(k).to_vec());
    }
    assert_eq!(h.node.state(), NodeState::Running);
    h.cycle_with(|k, frames| *frames = low(k).to_vec());
    assert_eq!(h.node.fault(), FaultCode::ContactLost);
}

/// A disabled supervisor never trips (the node as before it; for measuring blow-ups).
#[test]
fn disabled_supervisor_never_trips() {
    let cfg = NodeConfig {
        supervisor: ctrl_node::SupervisorConfig {
            enabled: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut h = Hil::with(cfg);
    let mut p = probe();
    p.output.e_track_m = 1.0;
    p.output.torque_limited = true;
    h.node = Node::new(cfg, p);
    h.cycle();
    h.command(CommandKind::Start);
    for _ in 0..1000 {
        h.cycle();
    }
    assert_eq!(h.node.state(), NodeState::Running);
}

/// A law that reports a non-finite intermediate latches ModelNonFinite before its torque goes
/// out, even though the torque it returned is finite (a saturated u can hide a NaN input).
#[test]
fn non_finite_model_term_latches_its_code_before_the_torque_goes_out() {
    let mut h = Hil::running();
    let mut p = probe();
    p.output.model_fault = ctrl_core::ModelFault::NonFinite;
    assert!(p.output.u_nm.iter().all(|u| u.is_finite()));
    h.node = Node::new(NodeConfig::default(), p);
    h.out.clear();
    h.cycle();
    h.command(CommandKind::Start);
    h.cycle();
    assert_eq!(
        (h.node.state(), h.node.fault()),
        (NodeState::Fault, FaultCode::ModelNonFinite)
    );
    assert_eq!(h.node.torque_nm(), [0.0; 4]);
    assert_eq!(h.torque_cmds().last().unwrap().u_nm, [0.0; 4]);
    assert!(h.torque_cmds().iter().all(|c| c.u_nm == [0.0; 4]));
    assert_eq!(h.sent(FrameKind::Fault).len(), 1);
    assert!(h.node.last_output().is_none());
    assert_eq!(h.node.counters().supervisor_trips, 1);
}

#[test]
fn status_carries_the_step_cost_the_board_set() {
    let mut h = Hil::running();
    let status = |h: &Hil| match h.sent(FrameKind::Status).last().copied() {
        Some((_, Message::Status(s))) => s,
        _ => panic!("no Status sent"),
    };
    while h.k % 100 != 6 {
        h.cycle();
    }
    assert_eq!(
        status(&h).step_cost,
        None,
        "nothing measured: not available"
    );
    let cost = can_protocol::StepCost {
        mean_cycles: 4751,
        max_cycles: 5145,
        over_budget: 998,
    };
    h.node.set_step_cost(Some(cost));
    h.cycle();
    while h.k % 100 != 6 {
        h.cycle();
    }
    assert_eq!(status(&h).step_cost, Some(cost));
}
