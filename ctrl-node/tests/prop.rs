//! Property test: no input sequence makes the node panic, command torque outside Running, or
//! hand the control law a non-finite value.

use can_protocol::*;
use ctrl_core::{ControlOutput, Measurement};
use ctrl_node::{ControlLaw, Node, NodeConfig};
use proptest::prelude::*;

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
            all.chain([m.lambda_n, m.t_s].iter()).all(|x| x.is_finite()),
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
    Raw(u16, usize, Vec<u8>),
    /// A protocol frame of kind `k` with random bytes and a correct CRC.
    Sealed(usize, Vec<u8>),
    /// The sensor frames of cycle `k`, with frame `drop` left out (4 = none) and an optional bit flip.
    Cycle(u32, usize, Option<(usize, usize, u8)>),
    /// A command.
    Command(u8, u8),
    /// Advance time by this many µs.
    Tick(u32),
}

fn action() -> impl Strategy<Value = Action> {
    const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    prop_oneof![
        1 => (0u16..=0x7FF, 0usize..16, prop::collection::vec(any::<u8>(), 64)).prop_map(|(i, l, d)| Action::Raw(i, LENS[l], d)),
        1 => (0usize..11, prop::collection::vec(any::<u8>(), 64)).prop_map(|(k, d)| Action::Sealed(k, d)),
        4 => (0u32..40, 0usize..8, prop::option::of((0usize..4, 0usize..24, 0u8..8))).prop_map(|(k, d, f)| Action::Cycle(k, d, f)),
        1 => (1u8..6, any::<u8>()).prop_map(|(c, n)| Action::Command(c, n)),
        2 => (0u32..8000).prop_map(Action::Tick),
    ]
}

fn sensor(k: u32) -> [RawFrame; 4] {
    let c = k as u8;
    let js = |arm| JointState {
        arm,
        q_rad: [0.5, -0.5],
        qd_rad_s: [0.0; 2],
        qm_rad: [0.5, -0.5],
        qmd_rad_s: [0.0; 2],
    };
    [
        Message::CycleStart(CycleStart {
            cycle: k,
            sim_time_us: k * 1000,
        })
        .encode(c)
        .frame,
        Message::JointState(js(Arm::Arm1)).encode(c).frame,
        Message::JointState(js(Arm::Arm2)).encode(c).frame,
        Message::Forces(Forces {
            fe_n: [1.0; 4],
            lambda_n: 10.0,
        })
        .encode(c)
        .frame,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn node_never_misbehaves(actions in prop::collection::vec(action(), 1..200)) {
        let mut node = Node::new(NodeConfig::default(), Probe::default());
        let mut now = 0u64;
        let mut sent = Vec::new();
        for a in actions {
            let mut sink = |f: RawFrame| sent.push(f);
            match a {
                Action::Raw(id, len, d) => node.on_frame(&RawFrame::new(id, &d[..len]).unwrap(), &mut sink),
                Action::Sealed(k, mut d) => {
                    let def = FrameKind::ALL[k].def();
                    d.truncate(def.len as usize);
                    can_protocol::frames::seal(def, &mut d);
                    node.on_frame(&RawFrame::new(def.id, &d).unwrap(), &mut sink);
                }
                Action::Cycle(k, drop, flip) => {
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
                    node.on_frame(&Message::Command(Command { command: cmd }).encode(n).frame, &mut sink);
                }
                Action::Tick(dt) => {
                    now += dt as u64;
                    node.tick(now, &mut sink);
                }
            }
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
    }
}
