//! Property test: no input sequence makes the node panic, command torque outside Running, or
//! hand the control law a non-finite value.

use can_protocol::*;
use ctrl_core::{ControlOutput, Measurement};
use ctrl_node::{ControlLaw, Node, NodeConfig};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{TestCaseError, TestRunner};

#[derive(Default)]
struct Probe {
    steps: u32,
}

impl ControlLaw for Probe {
    fn step(&mut self, m: &Measurement) -> ControlOutput {
        let all = m
            .q_rad
            .iter()
            .chain(&m.qd_rad_s)
            .chain(&m.qm_rad)
            .chain(&m.qmd_rad_s)
            .chain(&m.fe_n);
        assert!(
            all.chain([m.lambda_n].iter()).all(|x| x.is_finite()),
            "non-finite input {m:?}"
        );
        self.steps += 1;
        ControlOutput {
            u_nm: [1.0, -1.0, 2.0, -2.0],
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

#[derive(Clone, Debug)]
enum Action {
    /// Any id, any legal length, any bytes.
    Raw(StandardId, usize, Vec<u8>),
    /// A protocol frame of kind `k` with random bytes and a correct CRC.
    Sealed(usize, Vec<u8>),
    /// The next cycle (plus `skip` cycles, possibly a jump back): tick by the elapsed time,
    /// then its sensor frames, frame `drop` left out (≥ 4: none) and an optional bit flip.
    Cycle(i32, usize, Option<(usize, usize, u8)>),
    /// A command, with the next alive counter or (sometimes) a random one.
    Command(u8, Option<u8>),
    /// Advance time by this many µs.
    Tick(u32),
}

fn action() -> impl Strategy<Value = Action> {
    const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let skip = prop_oneof![8 => Just(0i32), 1 => 1i32..4, 1 => -3i32..0];
    prop_oneof![
        1 => (0u16..=0x7FF, 0usize..16, prop::collection::vec(any::<u8>(), 64)).prop_map(|(i, l, d)| Action::Raw(StandardId::new(i).unwrap(), LENS[l], d)),
        1 => (0usize..11, prop::collection::vec(any::<u8>(), 64)).prop_map(|(k, d)| Action::Sealed(k, d)),
        12 => (skip, 0usize..12, prop::option::weighted(0.2, (0usize..4, 0usize..24, 0u8..8)))
            .prop_map(|(s, d, f)| Action::Cycle(s, d, f)),
        2 => (prop_oneof![2 => Just(1u8), 1 => 1u8..6], prop::option::weighted(0.2, any::<u8>()))
            .prop_map(|(c, n)| Action::Command(c, n)),
        1 => (0u32..8000).prop_map(Action::Tick),
    ]
}

fn sensor(k: u32) -> [RawFrame; 4] {
    let js = |arm| JointState {
        arm,
        q_rad: [0.5, -0.5],
        qd_rad_s: [0.0; 2],
        qm_rad: [0.5, -0.5],
        qmd_rad_s: [0.0; 2],
    };
    let forces = Forces {
        fe_n: [1.0; 4],
        lambda_n: 10.0,
    };
    encode_sensor_set(
        k,
        k.wrapping_mul(1000),
        &[js(Arm::Arm1), js(Arm::Arm2)],
        &forces,
    )
    .map(|e| e.frame)
}

/// Play `actions` into a node, checking the invariants after each; returns how many actions
/// left the node in Running.
fn run(actions: Vec<Action>) -> Result<u32, TestCaseError> {
    let mut node = Node::new(NodeConfig::default(), Probe::default());
    let (mut now, mut k, mut running) = (0u64, 100u32, 0u32);
    let mut cmd_counter = TxCounter::new();
    let mut sent = Vec::new();
    for a in actions {
        let mut sink = |f: RawFrame| sent.push(f);
        match a {
            Action::Raw(id, len, d) => {
                node.on_frame(&RawFrame::new(id, &d[..len]).unwrap(), &mut sink)
            }
            Action::Sealed(i, mut d) => {
                let def = FrameKind::ALL[i].def();
                d.truncate(def.len as usize);
                // A cycle-bound frame: sealed in the cycle its tag names next to the HIL's.
                let tag = d.get(1).copied().unwrap_or(0);
                can_protocol::frames::seal_in_cycle(def, &mut d, cycle_of_tag(tag, k));
                node.on_frame(&RawFrame::new(def.id, &d).unwrap(), &mut sink);
            }
            Action::Cycle(skip, drop, flip) => {
                k = k.wrapping_add_signed(1 + skip);
                now += 1000 * (1 + skip.max(0) as u64);
                node.tick(now, &mut sink);
                for (i, f) in sensor(k).iter().enumerate() {
                    if i == drop {
                        continue;
                    }
                    let mut d = f.data().to_vec();
                    if let Some((j, byte, bit)) = flip {
                        if j == i && byte < d.len() {
                            d[byte] ^= 1 << bit;
                        }
                    }
                    node.on_frame(&RawFrame::new(f.id(), &d).unwrap(), &mut sink);
                }
            }
            Action::Command(c, n) => {
                let cmd = CommandKind::from_code(c).unwrap();
                let n = n.unwrap_or_else(|| cmd_counter.next_counter());
                node.on_frame(
                    &Message::Command(Command { command: cmd }).encode(n).frame,
                    &mut sink,
                );
            }
            Action::Tick(dt) => {
                now += dt as u64;
                node.tick(now, &mut sink);
            }
        }
        running += (node.state() == NodeState::Running) as u32;
        let t = node.torque_nm();
        if node.state() != NodeState::Running {
            prop_assert_eq!(t, [0.0; 4]);
        }
        prop_assert!(t.iter().all(|x| x.is_finite() && x.abs() <= 500.0));
        let c = node.counters();
        prop_assert!(c.control_steps <= c.sensor_sets);
        prop_assert_eq!(c.control_steps, node.law().steps);
    }
    // Everything the node sent is a valid protocol frame.
    for f in &sent {
        prop_assert!(Message::decode(f).is_ok(), "{:?}", f);
    }
    Ok(running)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn node_never_misbehaves(actions in prop::collection::vec(action(), 1..300)) {
        run(actions)?;
    }
}

#[test]
fn generator_reaches_running() {
    // Keep the property test honest: its inputs must drive the node into Running often.
    let mut runner = TestRunner::deterministic();
    let strategy = prop::collection::vec(action(), 100..300);
    let cases = 100;
    let reached = (0..cases)
        .filter(|_| run(strategy.new_tree(&mut runner).unwrap().current()).unwrap() > 0)
        .count();
    assert!(
        reached * 3 >= cases,
        "only {reached} of {cases} runs reached Running"
    );
}
