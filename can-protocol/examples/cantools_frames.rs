//! Write Rust-encoded frames (random and edge-case values of every frame) as JSON lines for
//! the independent cantools check (`scripts/check-cantools`, `tests/python/check_cantools.py`).
//!
//! `cargo run -p can-protocol --example cantools_frames -- OUT.jsonl [FRAMES_PER_TYPE]`
//!
//! Each line: `{"id": 257, "cycle": k, "data": "hex", "expect": {"signal": input value, ...}}`
//! (`cycle`: the cycle a frame with `E2E_CycleBound` = 1 is sealed in, `k mod 256` its alive
//! counter; every frame's counter is `k mod 256`). Physical
//! inputs are the values handed to the encoder (possibly outside the range: the checker clamps
//! them to the DBC range and expects saturation); ±∞ is written as ±1e300.

use can_protocol::signal::SignalKind;
use can_protocol::*;
use std::fmt::Write as _;
use std::io::Write as _;

/// xorshift64*: deterministic, no dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// One input value per signal of `def` (index 0, 1 = CRC and counter: unused).
fn inputs(def: &FrameDef, rng: &mut Rng, case: usize) -> Vec<f64> {
    def.signals
        .iter()
        .map(|s| match s.kind {
            SignalKind::Crc | SignalKind::AliveCounter => 0.0,
            SignalKind::Integer => {
                // Every code of an enum field is valid here except "last_reject" which also allows 0;
                // ranges come from the table and are the same in the DBC.
                let lo = if s.name == "command" { 1 } else { 0 };
                let hi = s.max as u64;
                // Status' step-cost signals: their maximum is the "not available" marker of all
                // three at once (case 0), so a random pick stays below it.
                let marker = s.name.starts_with("step");
                match case % 3 {
                    0 => hi as f64,
                    1 => lo as f64,
                    _ if marker => (lo + rng.below(hi - lo)) as f64,
                    _ => (lo + rng.below(hi - lo + 1)) as f64,
                }
            }
            SignalKind::Physical => {
                let edge = [
                    s.min,
                    s.max,
                    0.0,
                    s.factor,
                    -s.factor,
                    s.max + 0.4 * s.factor,
                    s.min - 0.4 * s.factor,
                    s.max * 1.5,
                    s.min * 3.0,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    1e30,
                ];
                if case < edge.len() {
                    edge[(case + s.start_bit as usize) % edge.len()]
                } else if rng.below(10) == 0 {
                    edge[rng.below(edge.len() as u64) as usize]
                } else {
                    // Mostly inside the range, sometimes a little outside.
                    s.min * 1.1 + rng.unit() * (s.max - s.min) * 1.1
                }
            }
        })
        .map(|v| {
            if v.is_finite() || v.is_infinite() {
                v
            } else {
                0.0
            }
        })
        .collect()
}

fn build(kind: FrameKind, v: &[f64]) -> Message {
    let f = |i: usize| v[i] as f32;
    let u = |i: usize| v[i] as u32;
    let state = |i: usize| NodeState::from_code(v[i] as u8).unwrap();
    let fault = |i: usize| FaultCode::from_code(v[i] as u8).unwrap();
    match kind {
        FrameKind::CycleStart => Message::CycleStart(CycleStart {
            cycle: u(2),
            sim_time_us: u(3),
        }),
        FrameKind::JointStateArm1 | FrameKind::JointStateArm2 => Message::JointState(JointState {
            arm: if kind == FrameKind::JointStateArm1 {
                Arm::Arm1
            } else {
                Arm::Arm2
            },
            q_rad: [f(2), f(3)],
            qd_rad_s: [f(4), f(5)],
            qm_rad: [f(6), f(7)],
            qmd_rad_s: [f(8), f(9)],
        }),
        FrameKind::Forces => Message::Forces(Forces {
            fe_n: [f(2), f(3), f(4), f(5)],
            lambda_n: f(6),
        }),
        FrameKind::TorqueCmd => Message::TorqueCmd(TorqueCmd {
            cycle: u(2),
            u_nm: [f(3), f(4), f(5), f(6)],
        }),
        FrameKind::Telemetry => Message::Telemetry(Telemetry {
            e_m: f(2),
            ed_m_s: f(3),
            e_lambda_n: f(4),
            e_fi_n: [f(5), f(6), f(7), f(8)],
        }),
        FrameKind::HeartbeatCtrl | FrameKind::HeartbeatHil => Message::Heartbeat(Heartbeat {
            sender: if kind == FrameKind::HeartbeatCtrl {
                Sender::Controller
            } else {
                Sender::Hil
            },
            state: state(2),
            count: u(3),
        }),
        FrameKind::Status => Message::Status(Status {
            state: state(2),
            fault: fault(3),
            compensation_on: v[4] != 0.0,
            torque_limited: v[5] != 0.0,
            synced: v[6] != 0.0,
            gains: [f(7), f(8), f(9)],
            last_reject: RejectReason::from_code(v[10] as u8),
            reject_count: v[11] as u16,
            lost_count: v[12] as u16,
            supervisor_trips: v[13] as u8,
            step_cost: (v[14] < f64::from(STEP_COST_NOT_AVAILABLE)).then(|| StepCost {
                mean_cycles: v[14] as u16,
                max_cycles: v[15] as u16,
                over_budget: v[16] as u16,
            }),
        }),
        FrameKind::Command => Message::Command(Command {
            command: CommandKind::from_code(v[2] as u8).unwrap(),
        }),
        FrameKind::Fault => Message::Fault(Fault {
            code: fault(2),
            cycle: u(3),
        }),
        FrameKind::CommandAck => Message::CommandAck(CommandAck {
            command: CommandKind::from_code(v[2] as u8).unwrap(),
            command_counter: v[3] as u8,
            result: RejectReason::from_code(v[4] as u8),
            state: state(5),
        }),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .expect("usage: cantools_frames OUT.jsonl [FRAMES_PER_TYPE]");
    let per_type: usize = args
        .next()
        .map_or(300, |n| n.parse().expect("FRAMES_PER_TYPE is a number"));
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut out = String::new();
    let mut n = 0;
    for kind in FrameKind::ALL {
        let def = kind.def();
        for case in 0..per_type {
            let v = inputs(def, &mut rng, case);
            let msg = build(kind, &v);
            // A cycle-bound frame is sealed in a random cycle with its tag as the alive counter
            // (the record gives the cycle: its bits 8..31 enter the CRC).
            let cycle = rng.next() as u32;
            let counter = cycle as u8;
            let enc = msg.encode_in_cycle(cycle);
            let hex: String = enc
                .frame
                .data()
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            write!(
                out,
                "{{\"id\": {}, \"cycle\": {cycle}, \"data\": \"{hex}\", \"expect\": {{\"alive_counter\": {counter}",
                def.id.as_raw()
            )
            .unwrap();
            for (s, x) in def.signals.iter().zip(&v).skip(2) {
                // The encoder sees the f32 of a physical input.
                let x = if s.kind == SignalKind::Physical {
                    *x as f32 as f64
                } else {
                    *x
                };
                let x = x.clamp(-1e300, 1e300);
                write!(out, ", \"{}\": {x:e}", s.name).unwrap();
            }
            out.push_str("}}\n");
            n += 1;
        }
    }
    std::fs::File::create(&path)
        .and_then(|mut f| f.write_all(out.as_bytes()))
        .expect("cannot write the output file");
    eprintln!("wrote {n} frames to {path}");
}
