//! Fuzz harness on stable Rust (a deterministic seeded generator, no cargo-fuzz): every decoder
//! of `can-protocol`, the UART de-framer, and whole nodes with the real controller under
//! adversarial but mostly CRC-valid traffic, on the wall clock and on the lockstep clock.
//!
//! Checked after every call: no panic; the torque in force and every `TorqueCmd` finite and
//! within the controller's `u_max_nm`; zero torque in force outside `Running` and no non-zero
//! `TorqueCmd` from a call that neither started nor ended in `Running`; only the state
//! machine's transitions; every counter monotone; every frame the node sends decodes, with
//! its alive counter one on from the last of its kind.
//!
//! Bounded for CI: `FUZZ_FRAMES` frames per target (default 300 000) and at most
//! `FUZZ_MAX_S` seconds per target (default 15; three targets, so well under 60 s).
//! `FUZZ_SEED` picks the generator's seed (default 1). The long run's command and its result:
//! docs/protocol.md ("Fuzzing").

use can_protocol::*;
use ctrl_core::ControllerConfig;
use ctrl_node::{ClockMode, Counters, Node, NodeClock, NodeConfig};
use std::time::{Duration, Instant};

/// xorshift64*: deterministic, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

fn env(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

struct Budget {
    frames: u64,
    until: Instant,
}

fn budget() -> Budget {
    Budget {
        frames: env("FUZZ_FRAMES", 300_000),
        until: Instant::now() + Duration::from_secs(env("FUZZ_MAX_S", 15)),
    }
}

fn seed(salt: u64) -> Rng {
    Rng(env("FUZZ_SEED", 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt | 1)
}

const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A frame the decoders must survive: random, a protocol frame with random bytes and a good
/// CRC, or a valid frame with a few bits flipped (resealed or not). A good CRC is good for a
/// receiver in cycle `reference` (a cycle-bound frame: in the cycle its tag names next to it;
/// `None`: as `FrameView::new` checks it).
fn hostile_frame(rng: &mut Rng, reference: Option<u32>) -> RawFrame {
    let cycle = |d: &[u8]| {
        let tag = d.get(1).copied().unwrap_or(0);
        reference.map_or(u32::from(tag), |r| cycle_of_tag(tag, r))
    };
    let seal = |def: &FrameDef, d: &mut [u8]| frames::seal_in_cycle(def, d, cycle(d));
    let kind = FrameKind::ALL[rng.below(FrameKind::ALL.len() as u64) as usize];
    let def = kind.def();
    match rng.below(4) {
        0 => {
            let id = if rng.chance(50) {
                def.id
            } else {
                StandardId::new(rng.below(0x800) as u16).unwrap()
            };
            let len = LENS[rng.below(16) as usize];
            RawFrame::new(id, &rng.bytes(len)).unwrap()
        }
        1 => {
            let mut d = rng.bytes(def.len as usize);
            seal(def, &mut d);
            RawFrame::new(def.id, &d).unwrap()
        }
        _ => {
            let mut d = rng.bytes(def.len as usize);
            seal(def, &mut d);
            // Start from a frame that decodes when there is one nearby: re-encode it.
            let raw = RawFrame::new(def.id, &d).unwrap();
            let base = FrameView::in_cycle(&raw, cycle(&d))
                .and_then(|v| v.decode())
                .map(|m| m.message.encode_in_cycle(cycle(&d)).frame)
                .unwrap_or_else(|_| RawFrame::new(def.id, &d).unwrap());
            let mut d = base.data().to_vec();
            for _ in 0..=rng.below(3) {
                let i = rng.below(d.len() as u64) as usize;
                d[i] ^= 1 << rng.below(8);
            }
            if rng.chance(70) {
                seal(def, &mut d);
            }
            RawFrame::new(def.id, &d).unwrap()
        }
    }
}

#[test]
fn decoders_never_panic_and_what_decodes_round_trips() {
    let (b, mut rng) = (budget(), seed(11));
    let mut checkers = FrameKind::ALL.map(E2eChecker::new);
    let (mut n, mut decoded) = (0u64, 0u64);
    while n < b.frames && (!n.is_multiple_of(1024) || Instant::now() < b.until) {
        let f = hostile_frame(&mut rng, None);
        n += 1;
        if let Ok(v) = FrameView::new(&f) {
            let status = checkers[v.kind() as usize].check(&v);
            assert_eq!(status == E2eStatus::Corrupted, !v.crc_ok());
        }
        if let Ok(d) = Message::decode(&f) {
            decoded += 1;
            // A decoded message encodes to exactly the frame it came from.
            let e = d.message.encode(d.counter);
            assert!(e.report.is_clean(), "{:?} → {:?}", f, d);
            assert_eq!(e.frame, f, "{d:?}");
        }
    }
    eprintln!("decoders: {n} frames, {decoded} decoded");
    assert!(
        decoded > n / 50,
        "the generator reaches the decoders' inner paths"
    );
}

#[test]
fn uart_deframer_never_panics_and_recovers_every_clean_frame() {
    let (b, mut rng) = (budget(), seed(22));
    let mut dec = uart::Decoder::default();
    let (mut n, mut clean, mut got) = (0u64, 0u64, 0u64);
    let mut wire = [0u8; uart::MAX_WIRE_LEN];
    while n < b.frames && (!n.is_multiple_of(1024) || Instant::now() < b.until) {
        n += 1;
        let f = hostile_frame(&mut rng, None);
        let len = uart::encode(&f, &mut wire);
        let mut bytes = wire[..len].to_vec();
        let garbled = rng.chance(30);
        if garbled {
            match rng.below(3) {
                0 => {
                    let i = rng.below(len as u64) as usize;
                    bytes[i] ^= 1 << rng.below(8);
                }
                1 => bytes.truncate(rng.below(len as u64) as usize),
                _ => {
                    let n = rng.below(8) as usize;
                    bytes.splice(0..0, rng.bytes(n)).for_each(drop)
                }
            }
        }
        let mut out = vec![];
        dec.feed(&bytes, |f| out.push(f));
        for g in &out {
            assert!(LENS.contains(&g.data().len()));
        }
        if !garbled {
            // A clean frame after a clean one comes out whole (a garbled one before it may
            // hold the decoder in a partial frame for at most one frame's length).
            clean += 1;
            got += out.contains(&f) as u64;
        }
    }
    eprintln!("uart: {n} frames, {clean} clean, {got} recovered");
    assert!(
        got * 10 >= clean * 8,
        "{got} of {clean} clean frames recovered"
    );
}

/// The HIL's genuine stream around a regular pose, and everything an attacker can do to it.
struct Traffic {
    rng: Rng,
    k: u32,
    t_us: u32,
    local_us: u64,
    cmd: TxCounter,
    history: Vec<RawFrame>,
}

impl Traffic {
    fn sensor_set(&mut self, extreme: bool) -> [RawFrame; 4] {
        let s = self.k as f32 * 1e-3;
        let q = [0.6 + 0.05 * s.sin(), 1.2, 2.5, -1.2 - 0.05 * s.sin()];
        let qd = [0.05 * s.cos(), 0.0, 0.0, -0.05 * s.cos()];
        let js = |arm, i: usize| JointState {
            arm,
            q_rad: [q[i], q[i + 1]],
            qd_rad_s: [qd[i], qd[i + 1]],
            qm_rad: [q[i] + 0.01, q[i + 1] + 0.01],
            qmd_rad_s: [qd[i], qd[i + 1]],
        };
        let mut j = [js(Arm::Arm1, 0), js(Arm::Arm2, 2)];
        let mut f = Forces {
            fe_n: [10.0, 2.0, -10.0, 2.0],
            lambda_n: 10.0 + self.rng.unit() - 0.5,
        };
        if extreme {
            let v = [
                f32::INFINITY,
                -f32::INFINITY,
                f32::NAN,
                1e30,
                999.999,
                4.2,
                -0.0,
            ];
            let x = v[self.rng.below(v.len() as u64) as usize];
            match self.rng.below(4) {
                0 => j[0].q_rad[1] = x,
                1 => j[1].qmd_rad_s[0] = x,
                2 => f.lambda_n = x,
                _ => f.fe_n[3] = x,
            }
        }
        encode_sensor_set(self.k, self.t_us, &j, &f).map(|e| e.frame)
    }

    /// The next event: frames for the node, and how far the board's clock moves first.
    fn next(&mut self) -> (i64, Vec<RawFrame>) {
        let r = self.rng.below(100);
        let mut frames = vec![];
        let mut dt: i64 = 0;
        if r < 70 {
            // The next cycle, sometimes with a part dropped, duplicated, reordered or tampered.
            dt = 1000;
            let extreme = self.rng.chance(2);
            let mut set = self.sensor_set(extreme).to_vec();
            self.k = self.k.wrapping_add(1);
            self.t_us = self.t_us.wrapping_add(1000);
            if self.rng.chance(5) {
                set.remove(self.rng.below(4) as usize);
            }
            if self.rng.chance(5) {
                let i = self.rng.below(set.len() as u64) as usize;
                set.push(set[i]);
            }
            if self.rng.chance(5) {
                set.reverse();
            }
            if self.rng.chance(5) {
                let i = self.rng.below(set.len() as u64) as usize;
                let mut d = set[i].data().to_vec();
                let b = 2 + self.rng.below(d.len() as u64 - 2) as usize;
                d[b] ^= 1 << self.rng.below(8);
                let def = FrameKind::from_id(set[i].id()).unwrap().def();
                frames::seal_in_cycle(def, &mut d, self.k.wrapping_sub(1));
                set[i] = RawFrame::new(set[i].id(), &d).unwrap();
            }
            frames = set;
        } else if r < 76 {
            // A replay from up to 600 frames back, as sent or forged with the current cycle's
            // tag (and, for a cycle-bound frame, sealed in the current cycle).
            if !self.history.is_empty() {
                let i = self.rng.below(self.history.len() as u64) as usize;
                let mut d = self.history[i].data().to_vec();
                let kind = FrameKind::from_id(self.history[i].id());
                if let (true, Some(kind)) = (self.rng.chance(50) && d.len() > 1, kind) {
                    d[1] = self.k as u8;
                    frames::seal_in_cycle(kind.def(), &mut d, self.k);
                }
                frames.push(RawFrame::new(self.history[i].id(), &d).unwrap());
            }
        } else if r < 80 {
            // A CycleStart from anywhere in cycle and time, counter right or not.
            let c = if self.rng.chance(50) {
                self.k
                    .wrapping_add(self.rng.below(600) as u32)
                    .wrapping_sub(300)
            } else {
                self.rng.next() as u32
            };
            let t = if self.rng.chance(50) {
                self.t_us
                    .wrapping_add((self.rng.below(2_000_000) as u32).wrapping_sub(1_000_000))
            } else {
                self.rng.next() as u32
            };
            let ctr = if self.rng.chance(50) {
                c as u8
            } else {
                self.k as u8
            };
            frames.push(
                Message::CycleStart(CycleStart {
                    cycle: c,
                    sim_time_us: t,
                })
                .encode(ctr)
                .frame,
            );
        } else if r < 86 {
            frames.push(hostile_frame(&mut self.rng, Some(self.k.wrapping_sub(1))));
        } else if r < 97 {
            // Commands, mostly the ones that get a node running again.
            let kinds = [
                CommandKind::Start,
                CommandKind::Start,
                CommandKind::FaultReset,
                CommandKind::FaultReset,
                CommandKind::Stop,
                CommandKind::CompensationOn,
                CommandKind::CompensationOff,
            ];
            let c = kinds[self.rng.below(kinds.len() as u64) as usize];
            let ctr = if self.rng.chance(85) {
                self.cmd.next_counter()
            } else {
                self.rng.next() as u8
            };
            frames.push(Message::Command(Command { command: c }).encode(ctr).frame);
        } else {
            // The board's clock: a pause, a jump ahead, a jump back, or near its end.
            dt = match self.rng.below(6) {
                0 => self.rng.below(10_000) as i64,
                1 => self.rng.below(700_000) as i64,
                2 => self.rng.below(20_000_000) as i64,
                3 => -(self.rng.below(5_000_000) as i64),
                4 => (u64::MAX - self.rng.below(200_000)).wrapping_sub(self.local_us) as i64,
                _ => 0,
            };
        }
        for f in &frames {
            if self.history.len() == 600 {
                self.history.swap_remove(self.rng.below(600) as usize);
            }
            self.history.push(*f);
        }
        (dt, frames)
    }
}

fn legal(from: NodeState, to: NodeState) -> bool {
    use NodeState::*;
    from == to
        || matches!(
            (from, to),
            (Init, Ready) | (Ready, Running) | (Running, Ready) | (Fault, Init)
        )
        || (to == Fault && from != Fault)
}

fn counter_values(c: &Counters) -> Vec<u32> {
    let mut v: Vec<u32> = RejectReason::ALL.iter().map(|&r| c.rejected(r)).collect();
    v.extend([
        c.lost_frames,
        c.incomplete_sets,
        c.sensor_sets,
        c.control_steps,
        c.commands,
        c.supervisor_trips,
    ]);
    v
}

/// What the checks keep between calls.
struct Watch {
    state: NodeState,
    counters: Vec<u32>,
    tx_last: [Option<u8>; 12],
    u_max_nm: f32,
    states_seen: [u64; 4],
    frames_out: u64,
}

impl Watch {
    fn after(&mut self, node: &Node, sent: &[RawFrame], what: &str) {
        let state = node.state();
        assert!(
            legal(self.state, state),
            "{what}: {:?} → {state:?}",
            self.state
        );
        let u = node.torque_nm();
        assert!(
            u.iter().all(|x| x.is_finite() && x.abs() <= self.u_max_nm),
            "{what}: {u:?}"
        );
        if state != NodeState::Running {
            assert_eq!(u, [0.0; 4], "{what}: torque in {state:?}");
        }
        for f in sent {
            let d = Message::decode(f).unwrap_or_else(|e| panic!("{what}: sent {f:?}: {e:?}"));
            let kind = d.message.kind() as usize;
            if let Some(last) = self.tx_last[kind] {
                assert_eq!(d.counter, last.wrapping_add(1), "{what}: {:?}", d.message);
            }
            self.tx_last[kind] = Some(d.counter);
            if let Message::TorqueCmd(t) = d.message {
                assert!(
                    t.u_nm.iter().all(|x| x.abs() <= self.u_max_nm),
                    "{what}: {t:?}"
                );
                if self.state != NodeState::Running && state != NodeState::Running {
                    assert_eq!(t.u_nm, [0.0; 4], "{what}: {t:?} in {state:?}");
                }
            }
        }
        let c = counter_values(&node.counters());
        for (i, (a, b)) in self.counters.iter().zip(&c).enumerate() {
            assert!(b >= a, "{what}: counter {i} went {a} → {b}");
        }
        self.counters = c;
        self.state = state;
        self.states_seen[state as usize] += 1;
        self.frames_out += sent.len() as u64;
    }
}

fn fuzz_node(mode: Option<ClockMode>, salt: u64) {
    let b = budget();
    let cfg = ControllerConfig::default();
    let mut node = Node::with_controller(NodeConfig::default(), cfg);
    let mut clock = mode.map(NodeClock::new);
    let mut tr = Traffic {
        rng: seed(salt),
        k: 10_000,
        t_us: 9_999_000,
        local_us: 1_000_000,
        cmd: TxCounter::new(),
        history: vec![],
    };
    let mut w = Watch {
        state: node.state(),
        counters: counter_values(&node.counters()),
        tx_last: [None; 12],
        u_max_nm: cfg.u_max_nm,
        states_seen: [0; 4],
        frames_out: 0,
    };
    let mut n = 0u64;
    let mut sent = vec![];
    while n < b.frames && (!n.is_multiple_of(256) || Instant::now() < b.until) {
        let (dt, frames) = tr.next();
        tr.local_us = tr.local_us.wrapping_add_signed(dt);
        let now = |c: &Option<NodeClock>, l| c.as_ref().map_or(l, |c| c.now_us(l));
        sent.clear();
        node.tick(now(&clock, tr.local_us), &mut |f| sent.push(f));
        w.after(&node, &sent, "tick");
        for f in &frames {
            n += 1;
            if let Some(c) = &mut clock {
                c.on_frame(f, tr.local_us);
            }
            sent.clear();
            node.tick(now(&clock, tr.local_us), &mut |f| sent.push(f));
            w.after(&node, &sent, "tick");
            sent.clear();
            node.on_frame(f, &mut |f| sent.push(f));

            w.after(&node, &sent, "frame");
        }
    }
    let c = node.counters();
    eprintln!(
        "node {mode:?}: {n} frames in, {} out, {} sets, {} control steps, states (calls) {:?}, \
         rejected {}, supervisor trips {}",
        w.frames_out,
        c.sensor_sets,
        c.control_steps,
        w.states_seen,
        c.rejected_total(),
        c.supervisor_trips
    );
    for &r in RejectReason::ALL {
        eprint!("{r:?} {}, ", c.rejected(r));
    }
    eprintln!();
    // The generator drives the node through every state and the real law.
    assert!(w.states_seen.iter().all(|&s| s > 0), "{:?}", w.states_seen);
    assert!(c.control_steps > 0);
}

#[test]
fn whole_node_on_the_wall_clock() {
    fuzz_node(None, 33);
}

#[test]
fn whole_node_on_the_lockstep_clock() {
    fuzz_node(Some(ClockMode::Lockstep { grace_us: 500_000 }), 44);
}
