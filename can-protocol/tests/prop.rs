//! Property tests: encode → decode round-trips every frame; decoding arbitrary input never panics.

use can_protocol::*;
use proptest::prelude::*;

fn state() -> impl Strategy<Value = NodeState> {
    prop::sample::select(NodeState::ALL)
}
fn fault() -> impl Strategy<Value = FaultCode> {
    prop::sample::select(FaultCode::ALL)
}
fn command() -> impl Strategy<Value = CommandKind> {
    prop::sample::select(CommandKind::ALL)
}
fn f(lim: f32) -> impl Strategy<Value = f32> {
    -lim..=lim
}

/// In-range messages of every frame type.
fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u32>(), any::<u32>()).prop_map(|(cycle, sim_time_us)| Message::CycleStart(
            CycleStart { cycle, sim_time_us }
        )),
        (
            any::<bool>(),
            [f(4.19), f(4.19)],
            [f(10.48), f(10.48)],
            [f(4.19), f(4.19)],
            [f(10.48), f(10.48)]
        )
            .prop_map(
                |(a, q_rad, qd_rad_s, qm_rad, qmd_rad_s)| Message::JointState(JointState {
                    arm: if a { Arm::Arm1 } else { Arm::Arm2 },
                    q_rad,
                    qd_rad_s,
                    qm_rad,
                    qmd_rad_s
                })
            ),
        ([f(1000.0), f(1000.0), f(1000.0), f(1000.0)], f(1000.0))
            .prop_map(|(fe_n, lambda_n)| Message::Forces(Forces { fe_n, lambda_n })),
        (any::<u32>(), [f(500.0), f(500.0), f(500.0), f(500.0)])
            .prop_map(|(cycle, u_nm)| Message::TorqueCmd(TorqueCmd { cycle, u_nm })),
        (
            f(0.5),
            f(2.5),
            f(1000.0),
            [f(1000.0), f(1000.0), f(1000.0), f(1000.0)]
        )
            .prop_map(|(e_m, ed_m_s, e_lambda_n, e_fi_n)| {
                Message::Telemetry(Telemetry {
                    e_m,
                    ed_m_s,
                    e_lambda_n,
                    e_fi_n,
                })
            }),
        (any::<bool>(), state(), any::<u32>()).prop_map(|(c, state, count)| Message::Heartbeat(
            Heartbeat {
                sender: if c { Sender::Controller } else { Sender::Hil },
                state,
                count
            }
        )),
        (
            state(),
            fault(),
            any::<[bool; 3]>(),
            [f(838.0), f(838.0), f(838.0)],
            prop::option::of(prop::sample::select(RejectReason::ALL)),
            any::<u16>(),
            (any::<u16>(), any::<u8>()),
            // 65 535 is the "not available" marker, so a measured figure stops below it.
            prop::option::of((0..u16::MAX, 0..u16::MAX, 0..u16::MAX))
        )
            .prop_map(
                |(
                    state,
                    fault,
                    b,
                    gains,
                    last_reject,
                    reject_count,
                    (lost_count, supervisor_trips),
                    step,
                )| Message::Status(Status {
                    state,
                    fault,
                    compensation_on: b[0],
                    torque_limited: b[1],
                    synced: b[2],
                    gains,
                    last_reject,
                    reject_count,
                    lost_count,
                    supervisor_trips,
                    step_cost: step.map(|(mean_cycles, max_cycles, over_budget)| StepCost {
                        mean_cycles,
                        max_cycles,
                        over_budget
                    }),
                })
            ),
        command().prop_map(|command| Message::Command(Command { command })),
        (fault(), any::<u32>()).prop_map(|(code, cycle)| Message::Fault(Fault { code, cycle })),
    ]
}

/// Each float of a message with the resolution of its signal.
fn floats(m: &Message) -> Vec<(f32, f64)> {
    match m {
        Message::JointState(j) => {
            let a = j.q_rad.iter().map(|&x| (x, 1e-6));
            let b = j.qd_rad_s.iter().map(|&x| (x, 1e-5));
            let c = j.qm_rad.iter().map(|&x| (x, 1e-6));
            let d = j.qmd_rad_s.iter().map(|&x| (x, 1e-5));
            a.chain(b).chain(c).chain(d).collect()
        }
        Message::Forces(x) => x
            .fe_n
            .iter()
            .chain([x.lambda_n].iter())
            .map(|&v| (v, 1e-3))
            .collect(),
        Message::TorqueCmd(t) => t.u_nm.iter().map(|&v| (v, 1e-3)).collect(),
        Message::Telemetry(t) => {
            let mut v = vec![(t.e_m, 1e-6), (t.ed_m_s, 1e-5), (t.e_lambda_n, 1e-3)];
            v.extend(t.e_fi_n.iter().map(|&x| (x, 1e-3)));
            v
        }
        Message::Status(s) => s.gains.iter().map(|&x| (x, 1e-4)).collect(),
        _ => vec![],
    }
}

/// The message with every float zeroed (to compare the rest exactly).
fn without_floats(m: &Message) -> Message {
    let mut m = *m;
    match &mut m {
        Message::JointState(j) => {
            j.q_rad = [0.0; 2];
            j.qd_rad_s = [0.0; 2];
            j.qm_rad = [0.0; 2];
            j.qmd_rad_s = [0.0; 2];
        }
        Message::Forces(x) => *x = Forces::default(),
        Message::TorqueCmd(t) => t.u_nm = [0.0; 4],
        Message::Telemetry(t) => *t = Telemetry::default(),
        Message::Status(s) => s.gains = [0.0; 3],
        _ => {}
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn encode_decode_round_trips(m in message(), counter in any::<u8>()) {
        let e = m.encode(counter);
        prop_assert!(e.report.is_clean(), "{:?}", e.report);
        let d = Message::decode(&e.frame).unwrap();
        prop_assert_eq!(d.counter, counter);
        prop_assert_eq!(without_floats(&d.message), without_floats(&m));
        for ((a, res), (b, _)) in floats(&m).into_iter().zip(floats(&d.message)) {
            // Half a step of quantisation plus the f32 rounding of the decoded value.
            let tol = res / 2.0 * (1.0 + 1e-9) + a.abs() as f64 * 2f64.powi(-24);
            prop_assert!(((a - b) as f64).abs() <= tol, "{} vs {} (tol {})", a, b, tol);
        }
    }

    #[test]
    fn out_of_range_saturates_and_still_decodes(m in message(), scale in 1.5f32..1e6) {
        // Blow every float up past its range: encode clamps (never wraps) and flags it.
        let mut big = m;
        let k = scale;
        match &mut big {
            Message::Forces(x) => { x.fe_n = [k * 1000.0, -k * 1000.0, k * 1000.0, -k * 1000.0]; x.lambda_n = k * 1000.0; }
            Message::TorqueCmd(t) => t.u_nm = [k * 500.0, -k * 500.0, k * 500.0, -k * 500.0],
            _ => return Ok(()),
        }
        let e = big.encode(0);
        prop_assert!(!e.report.is_clean());
        let d = Message::decode(&e.frame).unwrap().message;
        match d {
            Message::Forces(x) => prop_assert_eq!(x.fe_n, [1000.0, -1000.0, 1000.0, -1000.0]),
            Message::TorqueCmd(t) => prop_assert_eq!(t.u_nm, [500.0, -500.0, 500.0, -500.0]),
            _ => unreachable!(),
        }
    }

    #[test]
    fn decoding_arbitrary_frames_never_panics(raw_id in 0u16..=0x7FF, len_idx in 0usize..16, data in prop::collection::vec(any::<u8>(), 64)) {
        const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
        let id = StandardId::new(raw_id).unwrap();
        let f = RawFrame::new(id, &data[..LENS[len_idx]]).unwrap();
        let r = Message::decode(&f);
        if FrameKind::from_id(id).is_none() {
            prop_assert_eq!(r, Err(DecodeError::UnknownId));
        }
        if let Ok(v) = FrameView::new(&f) {
            let mut c = E2eChecker::new(v.kind());
            let _ = c.check(&v);
        }
    }

    #[test]
    fn known_ids_with_random_payload_never_panic(k in 0usize..11, data in prop::collection::vec(any::<u8>(), 64), fix_crc in any::<bool>()) {
        // A payload of the right length, optionally with a correct CRC, so that signal decoding runs.
        let def = FrameKind::ALL[k].def();
        let mut d = data[..def.len as usize].to_vec();
        if fix_crc {
            can_protocol::frames::seal(def, &mut d);
        }
        let f = RawFrame::new(def.id, &d).unwrap();
        let crc_ok = FrameView::new(&f).unwrap().crc_ok();
        match Message::decode(&f) {
            Ok(m) => {
                // Anything that decodes re-encodes to the same bytes.
                let again = m.message.encode(m.counter);
                prop_assert_eq!(again.frame.data(), f.data());
            }
            Err(e) => prop_assert!(crc_ok || e == DecodeError::BadCrc),
        }
        prop_assert!(crc_ok || !fix_crc || def.len == 0);
    }
}
