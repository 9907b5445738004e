//! Tests of the frame set: round trips, ranges, E2E, views.

use super::*;
use crate::codes::{CommandKind, DecodeError, FaultCode, NodeState, RejectReason};
use crate::raw::is_fd_len;
use crate::signal::Sender;
use crate::signal::SignalKind;
use crate::{RawFrame, StandardId};

fn sample_messages() -> [Message; 12] {
    [
        Message::Fault(Fault {
            code: FaultCode::SensorTimeout,
            cycle: 123_456,
        }),
        Message::Command(Command {
            command: CommandKind::CompensationOff,
        }),
        Message::CycleStart(CycleStart {
            cycle: 0xDEAD_BEEF,
            sim_time_us: 42_000,
        }),
        Message::JointState(JointState {
            arm: Arm::Arm1,
            q_rad: [1.234567, -3.0],
            qd_rad_s: [0.5, -10.0],
            qm_rad: [1.3, -3.0],
            qmd_rad_s: [0.00001, 0.0],
        }),
        Message::JointState(JointState {
            arm: Arm::Arm2,
            q_rad: [-0.7, 2.2],
            qd_rad_s: [-0.25, 0.125],
            qm_rad: [-0.71, 2.21],
            qmd_rad_s: [1.0, -1.0],
        }),
        Message::Forces(Forces {
            fe_n: [10.001, -10.0, -999.999, 0.0],
            lambda_n: 9.876,
        }),
        Message::TorqueCmd(TorqueCmd {
            cycle: 77,
            u_nm: [1.5, -2.25, 499.999, -0.001],
        }),
        Message::Heartbeat(Heartbeat {
            sender: Sender::Controller,
            state: NodeState::Running,
            count: 9,
        }),
        Message::Heartbeat(Heartbeat {
            sender: Sender::Hil,
            state: NodeState::Ready,
            count: u32::MAX,
        }),
        Message::Status(Status {
            state: NodeState::Fault,
            fault: FaultCode::SensorTimeout,
            compensation_on: true,
            torque_limited: false,
            synced: true,
            gains: [0.5, 0.0123, -800.0],
            last_reject: Some(RejectReason::Repeated),
            reject_count: 65535,
            lost_count: 3,
            supervisor_trips: 7,
            step_cost: Some(StepCost {
                mean_cycles: 4751,
                max_cycles: 65534,
                over_budget: 1000,
            }),
        }),
        Message::Telemetry(Telemetry {
            e_m: 0.000123,
            ed_m_s: -0.01,
            e_lambda_n: 0.4,
            e_fi_n: [1.0, -1.0, 999.0, -0.002],
        }),
        Message::CommandAck(CommandAck {
            command: CommandKind::Stop,
            command_counter: 200,
            result: Some(RejectReason::WrongSequence),
            state: NodeState::Ready,
        }),
    ]
}

#[test]
fn status_step_cost_not_available_and_saturation() {
    let Some(&Message::Status(base)) = sample_messages()
        .iter()
        .find(|m| matches!(m, Message::Status(_)))
    else {
        panic!("no Status sample")
    };
    let round = |step_cost| {
        let m = Message::Status(Status { step_cost, ..base });
        let raw = m.encode(3).frame;
        let Ok(Decoded {
            message: Message::Status(s),
            ..
        }) = Message::decode(&raw)
        else {
            panic!("Status does not decode")
        };
        (raw, s.step_cost)
    };
    let (raw, back) = round(None);
    assert_eq!(back, None);
    assert_eq!(&raw.data()[20..26], &[0xFF; 6], "65 535 in all three");
    let top = StepCost {
        mean_cycles: u16::MAX,
        max_cycles: u16::MAX,
        over_budget: u16::MAX,
    };
    let (raw, back) = round(Some(top));
    let below = u16::MAX - 1;
    assert_eq!(
        back,
        Some(StepCost {
            mean_cycles: below,
            max_cycles: below,
            over_budget: below
        }),
        "a measured figure saturates below the marker"
    );
    assert_eq!(&raw.data()[20..22], &below.to_le_bytes());
    let cost = StepCost {
        mean_cycles: 0,
        max_cycles: 5145,
        over_budget: 3,
    };
    assert_eq!(round(Some(cost)).1, Some(cost));
}

#[test]
fn frames_that_share_a_codec_share_their_tables() {
    // encode/decode use JointStateArm1's and HeartbeatCtrl's tables for their twins.
    for (a, b) in [
        (FrameKind::JointStateArm1, FrameKind::JointStateArm2),
        (FrameKind::HeartbeatCtrl, FrameKind::HeartbeatHil),
    ] {
        assert_eq!(a.def().signals, b.def().signals);
        assert_eq!(a.def().reserved, b.def().reserved);
        assert_eq!(a.def().len, b.def().len);
    }
}

#[test]
fn from_id_finds_exactly_the_table_identifiers() {
    // Every 11-bit identifier: the match agrees with a scan of the table (a kind missing
    // from the match, or an identifier typed into it twice, fails here).
    for id in (0..=0x7FF).map(|raw| StandardId::new(raw).unwrap()) {
        let scan = DEFS.iter().find(|d| d.id == id).map(|d| d.kind);
        assert_eq!(FrameKind::from_id(id), scan, "id {id:#x}");
    }
}

#[test]
fn table_is_consistent() {
    let mut ids = [StandardId::ZERO; 12];
    for (i, (d, k)) in DEFS.iter().zip(FrameKind::ALL).enumerate() {
        assert_eq!(d.kind, k, "DEFS is indexed by FrameKind");
        assert_eq!(k.def().kind, k);
        assert_eq!(FrameKind::from_id(d.id), Some(k));
        assert!(is_fd_len(d.len as usize), "{}", d.name);
        ids[i] = d.id;
        assert_eq!(d.signals[0].kind, SignalKind::Crc);
        assert_eq!((d.signals[0].start_bit, d.signals[0].bits), (0, 8));
        assert_eq!(d.signals[1].kind, SignalKind::AliveCounter);
        assert_eq!((d.signals[1].start_bit, d.signals[1].bits), (8, 8));
        let mut used = [false; 512];
        for s in d.signals {
            assert!(s.bits >= 1 && s.bits <= 32, "{}.{}", d.name, s.name);
            let end = s.start_bit as usize + s.bits as usize;
            assert!(
                end <= d.len as usize * 8,
                "{}.{} beyond the frame",
                d.name,
                s.name
            );
            for u in &mut used[s.start_bit as usize..end] {
                assert!(!*u, "{}.{} overlaps", d.name, s.name);
                *u = true;
            }
            let field = if s.signed {
                (-(1i64 << (s.bits - 1)), (1i64 << (s.bits - 1)) - 1)
            } else {
                (0, (1i64 << s.bits) - 1)
            };
            assert!(
                s.raw_min() >= field.0 && s.raw_max() <= field.1,
                "{}.{} range exceeds field",
                d.name,
                s.name
            );
            if let Some(m) = s.invalid_marker() {
                assert!(m < s.raw_min(), "{}.{} marker inside range", d.name, s.name);
            }
        }
        for byte in 0..d.len as usize {
            let m = (0..8)
                .filter(|b| !used[byte * 8 + b])
                .fold(0u8, |m, b| m | 1 << b);
            assert_eq!(d.reserved_mask(byte), m, "{} byte {byte}", d.name);
        }
    }
    // Sorted by id = priority; the fault frame has the highest priority.
    assert!(ids.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(FrameKind::Fault.id(), ids[0]);
    let mut data_ids: [u16; 12] = core::array::from_fn(|i| DEFS[i].data_id);
    data_ids.sort_unstable();
    assert!(data_ids.windows(2).all(|w| w[0] != w[1]), "data IDs unique");
}

#[test]
fn resolution_and_range_requirements() {
    // The resolution table of docs/protocol.md ("Frames"): angles ≤ 1e-6 rad, angular velocities ≤ 1e-5 rad/s,
    // forces ≤ 1e-3 N over ≥ ±1000 N, torques ≤ 1e-3 N·m over ≥ ±500 N·m, positions ≤ 1e-6 m.
    let mut seen = 0;
    for d in &DEFS {
        for s in d.signals {
            let (res, range) = match s.unit {
                "rad" => (1e-6, core::f64::consts::PI),
                "rad/s" => (1e-5, 0.0),
                "N" => (1e-3, 1000.0),
                "N.m" => (1e-3, 500.0),
                "m" => (1e-6, 0.0),
                _ => continue,
            };
            seen += 1;
            assert!(
                s.factor <= res * (1.0 + 1e-12),
                "{}.{} resolution {}",
                d.name,
                s.name,
                s.factor
            );
            assert!(
                s.max >= range && s.min <= -range,
                "{}.{} range",
                d.name,
                s.name
            );
        }
    }
    assert!(seen > 30);
}

#[test]
fn every_frame_round_trips() {
    for (i, m) in sample_messages().iter().enumerate() {
        let e = m.encode(i as u8 * 17);
        assert!(e.report.is_clean(), "{m:?}: {:?}", e.report);
        assert_eq!(e.frame.id(), m.kind().id());
        assert_eq!(e.frame.data().len(), m.kind().def().len as usize);
        let d = Message::decode(&e.frame).unwrap();
        assert_eq!(d.counter, i as u8 * 17);
        assert_eq!(d.message.kind(), m.kind());
        assert_close(m, &d.message);
    }
}

fn floats(m: &Message) -> flat::Floats {
    flat::floats(m)
}

/// Flattening helper for comparisons (test-only, no alloc needed).
mod flat {
    use super::super::*;
    pub struct Floats(pub [f32; 10], pub usize, pub [f64; 10]);
    pub fn floats(m: &Message) -> Floats {
        let mut v = [0f32; 10];
        let mut r = [0f64; 10];
        let vals: &[(f32, f64)] = &match m {
            Message::JointState(j) => [
                (j.q_rad[0], 1e-6),
                (j.q_rad[1], 1e-6),
                (j.qd_rad_s[0], 1e-5),
                (j.qd_rad_s[1], 1e-5),
                (j.qm_rad[0], 1e-6),
                (j.qm_rad[1], 1e-6),
                (j.qmd_rad_s[0], 1e-5),
                (j.qmd_rad_s[1], 1e-5),
                (0.0, 0.0),
                (0.0, 0.0),
            ],
            Message::Forces(f) => {
                let mut a = [(0.0, 0.0); 10];
                for (i, x) in f.fe_n.iter().chain([f.lambda_n].iter()).enumerate() {
                    a[i] = (*x, 1e-3);
                }
                a
            }
            Message::TorqueCmd(t) => {
                let mut a = [(0.0, 0.0); 10];
                for (i, x) in t.u_nm.iter().enumerate() {
                    a[i] = (*x, 1e-3);
                }
                a[9] = (t.cycle as f32, 0.0);
                a
            }
            Message::Telemetry(t) => {
                let mut a = [(0.0, 0.0); 10];
                a[0] = (t.e_m, 1e-6);
                a[1] = (t.ed_m_s, 1e-5);
                a[2] = (t.e_lambda_n, 1e-3);
                for (i, x) in t.e_fi_n.iter().enumerate() {
                    a[3 + i] = (*x, 1e-3);
                }
                a
            }
            Message::Status(s) => {
                let mut a = [(0.0, 0.0); 10];
                for (i, x) in s.gains.iter().enumerate() {
                    a[i] = (*x, 1e-4);
                }
                a
            }
            _ => [(0.0, 0.0); 10],
        };
        for (i, (x, res)) in vals.iter().enumerate() {
            v[i] = *x;
            r[i] = *res;
        }
        Floats(v, vals.len(), r)
    }
}

fn assert_close(a: &Message, b: &Message) {
    let (fa, fb) = (floats(a), floats(b));
    for i in 0..fa.1 {
        let tol = fa.2[i] / 2.0 + (fa.0[i].abs() as f64) * 2f64.powi(-23);
        assert!(
            ((fa.0[i] - fb.0[i]) as f64).abs() <= tol,
            "signal {i}: {} vs {} (tol {tol})\n{a:?}\n{b:?}",
            fa.0[i],
            fb.0[i]
        );
    }
    // Non-float content must be identical.
    match (a, b) {
        (Message::Status(x), Message::Status(y)) => {
            assert_eq!(
                (
                    x.state,
                    x.fault,
                    x.compensation_on,
                    x.torque_limited,
                    x.synced
                ),
                (
                    y.state,
                    y.fault,
                    y.compensation_on,
                    y.torque_limited,
                    y.synced
                )
            );
            assert_eq!(
                (
                    x.last_reject,
                    x.reject_count,
                    x.lost_count,
                    x.supervisor_trips
                ),
                (
                    y.last_reject,
                    y.reject_count,
                    y.lost_count,
                    y.supervisor_trips
                )
            );
        }
        (Message::TorqueCmd(x), Message::TorqueCmd(y)) => assert_eq!(x.cycle, y.cycle),
        (Message::JointState(x), Message::JointState(y)) => assert_eq!(x.arm, y.arm),
        (Message::Telemetry(_), _) | (Message::Forces(_), _) => {}
        _ => assert_eq!(a, b),
    }
}

#[test]
fn sensor_set_carries_the_cycle_tag() {
    let js = JointState {
        arm: Arm::Arm2,
        q_rad: [0.1, 0.2],
        qd_rad_s: [0.0; 2],
        qm_rad: [0.1, 0.2],
        qmd_rad_s: [0.0; 2],
    };
    let set = encode_sensor_set(0x1_0203, 5, &[js, js], &Forces::default());
    let kinds = [
        FrameKind::CycleStart,
        FrameKind::JointStateArm1,
        FrameKind::JointStateArm2,
        FrameKind::Forces,
    ];
    for (e, k) in set.iter().zip(kinds) {
        let d = FrameView::in_cycle(&e.frame, 0x1_0203)
            .unwrap()
            .decode()
            .unwrap();
        assert_eq!(d.counter, 0x03);
        assert_eq!(d.message.kind(), k);
        // The parts are bound to their cycle: seen from 256 cycles later (same tag) or
        // as a frame of cycle 3 their CRC fails; CycleStart carries its cycle anyway.
        for other in [0x1_0303, 0x1_0103, 0x2_0203, 0x03] {
            let v = FrameView::in_cycle(&e.frame, other).unwrap();
            assert_eq!(v.crc_ok(), !k.cycle_bound(), "{k:?} from {other:#x}");
        }
        assert_eq!(FrameView::new(&e.frame).unwrap().crc_ok(), !k.cycle_bound());
    }
    // Seen from the cycle before (the part of the next cycle arrives early) it passes.
    assert!(FrameView::in_cycle(&set[3].frame, 0x1_0202)
        .unwrap()
        .crc_ok());
    // Below cycle 256 a part encoded alone equals the sensor set's.
    let small = encode_sensor_set(200, 5, &[js, js], &Forces::default());
    assert_eq!(
        small[3].frame,
        Message::Forces(Forces::default()).encode(200).frame
    );
    assert!(FrameView::new(&small[3].frame).unwrap().crc_ok());
}

/// The worked example of docs/protocol.md ("E2E protection"): Forces of cycle 0x0001_2345,
/// every signal 0: CRC over 03 C1 | 23 01 00 | 45 00×14 = 0x07 (0x34 without the cycle).
#[test]
fn worked_example_of_the_cycle_binding() {
    let f = Message::Forces(Forces::default()).encode_in_cycle(0x0001_2345);
    let mut want = [0u8; 16];
    want[..2].copy_from_slice(&[0x07, 0x45]);
    assert_eq!(f.frame.data(), &want);
    assert_eq!(crate::crc::e2e_crc(0xC103, &want[1..]), 0x34);
}

#[test]
fn cycle_of_tag_is_the_nearest_cycle_with_that_tag() {
    assert_eq!(cycle_of_tag(0x05, 0x305), 0x305);
    assert_eq!(cycle_of_tag(0x06, 0x305), 0x306);
    // The tag wraps 255 → 0 into the next 256 block.
    assert_eq!(cycle_of_tag(0x00, 0x2FF), 0x300);
    assert_eq!(cycle_of_tag(0xFF, 0x300), 0x2FF);
    assert_eq!(cycle_of_tag(0x85, 0x305), 0x285, "128 back");
    assert_eq!(cycle_of_tag(0x84, 0x305), 0x384, "127 on");
    assert_eq!(
        cycle_of_tag(0x00, u32::MAX),
        0,
        "wraps with the 32-bit cycle"
    );
    assert_eq!(cycle_of_tag(0xFF, 0), u32::MAX);
    for r in [0u32, 1, 255, 256, 0x1234_5678, u32::MAX] {
        for t in 0..=255u8 {
            let c = cycle_of_tag(t, r);
            assert_eq!(c as u8, t);
            assert!((c.wrapping_sub(r).wrapping_add(128)) < 256, "{r} {t}");
        }
    }
}

#[test]
fn cycle_follower_checks_parts_in_the_cycle_of_the_last_cycle_start() {
    let js = JointState {
        arm: Arm::Arm1,
        q_rad: [0.1, 0.2],
        qd_rad_s: [0.0; 2],
        qm_rad: [0.1, 0.2],
        qmd_rad_s: [0.0; 2],
    };
    let set = |k| encode_sensor_set(k, k * 1000, &[js, js], &Forces::default());
    let mut f = CycleFollower::new();
    for k in [0u32, 1, 254, 255, 256, 257, 70_000] {
        for e in set(k) {
            assert!(f.view(&e.frame).unwrap().crc_ok(), "cycle {k}");
        }
        assert_eq!(f.cycle(), Some(k));
    }
    // A part of cycle 70 000 − 256 does not pass in cycle 70 000.
    assert!(!f.view(&set(70_000 - 256)[1].frame).unwrap().crc_ok());
}

/// The word-wise reserved-bit check agrees with a byte-wise one for every bit of every frame.
#[test]
fn reserved_bits_word_check_equals_byte_check() {
    for def in DEFS.iter() {
        let n = def.len as usize;
        let byte_check = |d: &[u8]| d.iter().zip(def.reserved.iter()).any(|(&b, &m)| b & m != 0);
        for bit in 0..n * 8 {
            let mut d = [0u8; 64];
            d[bit / 8] = 1 << (bit % 8);
            let want = byte_check(&d[..n]);
            assert_eq!(
                Reader::new(def, def.signals, &d[..n]).is_err(),
                want,
                "{} bit {bit}",
                def.name
            );
        }
        let mut all = [0xFFu8; 64];
        assert_eq!(
            Reader::new(def, def.signals, &all[..n]).is_err(),
            byte_check(&all[..n])
        );
        all[..n]
            .iter_mut()
            .zip(def.reserved.iter())
            .for_each(|(b, m)| *b &= !m);
        assert!(
            Reader::new(def, def.signals, &all[..n]).is_ok(),
            "{}",
            def.name
        );
    }
    // Lengths that are not a multiple of 4 (the byte tail).
    let def = FrameKind::CycleStart.def();
    for n in 0..=def.len as usize {
        let d = [0xFFu8; 64];
        let want = d[..n]
            .iter()
            .zip(def.reserved.iter())
            .any(|(&b, &m)| b & m != 0);
        assert_eq!(
            Reader::new(def, def.signals, &d[..n]).is_err(),
            want,
            "len {n}"
        );
    }
}

#[test]
fn encode_into_a_used_frame_equals_encode() {
    let msgs = [
        Message::TorqueCmd(TorqueCmd {
            cycle: 7,
            u_nm: [1.0, -2.0, 3.0, 1e9],
        }),
        Message::Forces(Forces {
            fe_n: [1.0, 2.0, 3.0, 4.0],
            lambda_n: 5.0,
        }),
        Message::Command(Command {
            command: CommandKind::Start,
        }),
    ];
    for m in msgs {
        for junk in [0usize, 8, 24, 64] {
            let mut f = RawFrame::new(StandardId::MAX, &[0xFF; 64][..junk]).unwrap();
            let r = m.encode_into(9, &mut f);
            let e = m.encode(9);
            assert_eq!((f, r), (e.frame, e.report), "{m:?} over {junk} bytes");
            // The derived PartialEq is only right if the bytes beyond the length are zero.
            assert_eq!(f, RawFrame::new(f.id(), f.data()).unwrap());
        }
    }
}

#[test]
fn encode_saturates_and_flags_never_wraps() {
    let m = Message::Forces(Forces {
        fe_n: [2000.0, -1e9, f32::INFINITY, 5.0],
        lambda_n: f32::NAN,
    });
    let e = m.encode(0);
    assert_eq!(
        e.report.saturated,
        0b1110 << 1,
        "fe1x, fe1y, fe2x saturated"
    );
    assert_eq!(e.report.nan, 1 << 6, "lambda NaN");
    let mut ok = m;
    if let Message::Forces(f) = &mut ok {
        f.lambda_n = 1.0;
    }
    let d = Message::decode(&ok.encode(0).frame).unwrap();
    let Message::Forces(f) = d.message else {
        panic!("{d:?}")
    };
    assert_eq!(f.fe_n[0], 1000.0);
    assert_eq!(f.fe_n[1], -1000.0);
    assert_eq!(f.fe_n[2], 1000.0);
    // The NaN frame is rejected by the receiver.
    assert_eq!(Message::decode(&e.frame), Err(DecodeError::InvalidSignal));
    // Integer fields saturate too (Status counters are u16 on the Rust side, so use a
    // torque just past the range).
    let t = Message::TorqueCmd(TorqueCmd {
        cycle: 1,
        u_nm: [500.0006, -500.0006, 500.0004, 0.0],
    })
    .encode(0);
    assert_eq!(t.report.saturated, 0b11 << 3);
}

fn tamper(f: &RawFrame, edit: impl FnOnce(&mut [u8])) -> RawFrame {
    let mut d = [0u8; 64];
    let n = f.data().len();
    d[..n].copy_from_slice(f.data());
    edit(&mut d[..n]);
    let def = FrameKind::from_id(f.id()).unwrap().def();
    seal(def, &mut d[..n]);
    RawFrame::new(f.id(), &d[..n]).unwrap()
}

#[test]
fn every_decode_error() {
    let msgs = sample_messages();
    let cs = msgs[2].encode(0).frame;
    assert_eq!(
        Message::decode(&RawFrame::new(StandardId::MAX, &[0; 8]).unwrap()),
        Err(DecodeError::UnknownId)
    );
    assert_eq!(
        Message::decode(&RawFrame::new(cs.id(), &cs.data()[..8]).unwrap()),
        Err(DecodeError::WrongLength)
    );
    let mut flipped = [0u8; 12];
    flipped.copy_from_slice(cs.data());
    flipped[7] ^= 4;
    assert_eq!(
        Message::decode(&RawFrame::new(cs.id(), &flipped).unwrap()),
        Err(DecodeError::BadCrc)
    );
    // Reserved bits 80..96 of CycleStart.
    assert_eq!(
        Message::decode(&tamper(&cs, |d| d[11] = 0x80)),
        Err(DecodeError::ReservedBits)
    );
    // Force raw value just past +1000 N with a good CRC.
    let forces = msgs[5].encode(0).frame;
    let sig = FrameKind::Forces.def().signals[crate::field::forces::FE1X_N];
    assert_eq!(
        Message::decode(&tamper(&forces, |d| sig.write_raw(d, 1_000_001))),
        Err(DecodeError::OutOfRange)
    );
    assert_eq!(
        Message::decode(&tamper(&forces, |d| sig.write_raw(d, -(1 << 20)))),
        Err(DecodeError::InvalidSignal)
    );
    let cmd = msgs[1].encode(0).frame;
    assert_eq!(
        Message::decode(&tamper(&cmd, |d| d[2] = 0)),
        Err(DecodeError::BadEnum)
    );
    assert_eq!(
        Message::decode(&tamper(&cmd, |d| d[2] = 6)),
        Err(DecodeError::BadEnum)
    );
    let status = msgs[9].encode(0).frame;
    assert_eq!(
        Message::decode(&tamper(&status, |d| d[2] = 4)),
        Err(DecodeError::BadEnum),
        "state"
    );
    assert_eq!(
        Message::decode(&tamper(&status, |d| d[3] = FaultCode::MAX_CODE + 1)),
        Err(DecodeError::BadEnum),
        "fault code"
    );
    assert_eq!(
        Message::decode(&tamper(&status, |d| d[14] = RejectReason::MAX_CODE + 1)),
        Err(DecodeError::BadEnum),
        "reject reason"
    );
    assert_eq!(
        Message::decode(&tamper(&status, |d| d[4] |= 0x08)),
        Err(DecodeError::ReservedBits)
    );
}
