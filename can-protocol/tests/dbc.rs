//! `protocol.dbc` matches the Rust frame table: parsed here with a small independent parser.

use can_protocol::{Schedule, DEFS};

const DBC: &str = include_str!("../protocol.dbc");

#[derive(Debug)]
struct Sig {
    name: String,
    start: u16,
    bits: u8,
    little_endian: bool,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    unit: String,
}

#[derive(Debug, Default)]
struct Msg {
    id: u16,
    name: String,
    len: u8,
    sender: String,
    sigs: Vec<Sig>,
    attrs: Vec<(String, String)>,
}

fn parse_sg(line: &str) -> Sig {
    // SG_ name : start|bits@1- (factor,offset) [min|max] "unit" receivers
    let rest = line.trim().strip_prefix("SG_ ").unwrap();
    let (name, rest) = rest.split_once(" : ").unwrap();
    let (pos, rest) = rest.split_once(' ').unwrap();
    let (start, rest_pos) = pos.split_once('|').unwrap();
    let (bits, fmt) = rest_pos.split_once('@').unwrap();
    let (fo, rest) = rest
        .trim()
        .strip_prefix('(')
        .unwrap()
        .split_once(')')
        .unwrap();
    let (factor, offset) = fo.split_once(',').unwrap();
    let (mm, rest) = rest
        .trim()
        .strip_prefix('[')
        .unwrap()
        .split_once(']')
        .unwrap();
    let (min, max) = mm.split_once('|').unwrap();
    let unit = rest
        .trim()
        .strip_prefix('"')
        .unwrap()
        .split_once('"')
        .unwrap()
        .0;
    Sig {
        name: name.trim().to_string(),
        start: start.parse().unwrap(),
        bits: bits.parse().unwrap(),
        little_endian: fmt.starts_with('1'),
        signed: fmt.ends_with('-'),
        factor: factor.parse().unwrap(),
        offset: offset.parse().unwrap(),
        min: min.parse().unwrap(),
        max: max.parse().unwrap(),
        unit: unit.to_string(),
    }
}

fn parse() -> (Vec<Msg>, Vec<String>) {
    let mut msgs: Vec<Msg> = Vec::new();
    let mut global = Vec::new();
    for line in DBC.lines() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            let mut it = rest.split_whitespace();
            let id = it.next().unwrap().parse().unwrap();
            let name = it.next().unwrap().trim_end_matches(':').to_string();
            let len = it.next().unwrap().parse().unwrap();
            let sender = it.next().unwrap().to_string();
            msgs.push(Msg {
                id,
                name,
                len,
                sender,
                ..Default::default()
            });
        } else if t.starts_with("SG_ ") {
            msgs.last_mut()
                .expect("SG_ before BO_")
                .sigs
                .push(parse_sg(t));
        } else if let Some(rest) = t.strip_prefix("BA_ ") {
            let (attr, rest) = rest.split_once(' ').unwrap();
            let attr = attr.trim_matches('"').to_string();
            if let Some(r) = rest.strip_prefix("BO_ ") {
                let mut it = r.trim_end_matches(';').split_whitespace();
                let id: u16 = it.next().unwrap().parse().unwrap();
                let v = it.next().unwrap().to_string();
                msgs.iter_mut()
                    .find(|m| m.id == id)
                    .expect("BA_ for unknown message")
                    .attrs
                    .push((attr, v));
            } else {
                global.push(format!("{attr} {}", rest.trim_end_matches(';')));
            }
        }
    }
    (msgs, global)
}

fn attr<'a>(m: &'a Msg, name: &str) -> Option<&'a str> {
    m.attrs
        .iter()
        .find(|(a, _)| a == name)
        .map(|(_, v)| v.as_str())
}

#[test]
fn dbc_matches_rust_definitions() {
    let (msgs, global) = parse();
    assert!(
        global.iter().any(|g| g == "BusType \"CAN FD\""),
        "{global:?}"
    );
    assert_eq!(msgs.len(), DEFS.len());
    for d in &DEFS {
        let m = msgs
            .iter()
            .find(|m| m.id == d.id.as_raw())
            .unwrap_or_else(|| panic!("{} missing", d.name));
        assert_eq!(m.name, d.name);
        assert_eq!(m.len, d.len, "{}", d.name);
        let sender = match d.sender {
            can_protocol::Sender::Hil => "HIL",
            can_protocol::Sender::Controller => "CTRL",
        };
        assert_eq!(m.sender, sender, "{}", d.name);
        assert_eq!(
            attr(m, "VFrameFormat"),
            Some("14"),
            "{} must be StandardCAN_FD",
            d.name
        );
        assert_eq!(attr(m, "CANFD_BRS"), Some("1"), "{}", d.name);
        assert_eq!(
            attr(m, "E2E_DataID").map(|v| v.parse::<u16>().unwrap()),
            Some(d.data_id),
            "{}",
            d.name
        );
        // Only the cycle-bound sensor parts carry E2E_CycleBound = 1 (the default is 0).
        assert_eq!(
            attr(m, "E2E_CycleBound"),
            d.kind.cycle_bound().then_some("1"),
            "{}",
            d.name
        );
        let cycle: u32 = attr(m, "GenMsgCycleTime").unwrap().parse().unwrap();
        let (want_cycle, want_slot) = match d.schedule {
            Schedule::EveryCycle => (1, None),
            Schedule::Slotted { period, offset } => (period, Some(offset)),
            Schedule::Event => (0, None),
        };
        assert_eq!(cycle, want_cycle, "{}", d.name);
        assert_eq!(
            attr(m, "GenMsgSlotOffset").map(|v| v.parse::<u32>().unwrap()),
            want_slot,
            "{}",
            d.name
        );
        assert_eq!(m.sigs.len(), d.signals.len(), "{} signal count", d.name);
        for s in d.signals {
            let p = m
                .sigs
                .iter()
                .find(|p| p.name == s.name)
                .unwrap_or_else(|| panic!("{}.{} missing", d.name, s.name));
            let what = format!("{}.{}", d.name, s.name);
            assert!(p.little_endian, "{what}");
            assert_eq!(
                (p.start, p.bits, p.signed),
                (s.start_bit, s.bits, s.signed),
                "{what}"
            );
            assert_eq!(p.factor, s.factor, "{what}");
            assert_eq!(p.offset, s.offset, "{what}");
            let tol = s.factor * 1e-6;
            assert!(
                (p.min - s.min).abs() <= tol && (p.max - s.max).abs() <= tol,
                "{what} range {p:?}"
            );
            assert_eq!(p.unit, s.unit, "{what}");
        }
    }
}

#[test]
fn dbc_file_is_the_generated_one() {
    let mut s = String::new();
    can_protocol::dbc::write_dbc(&mut s).unwrap();
    assert!(
        s == DBC,
        "protocol.dbc is stale: run `cargo run -p can-protocol --example gen_dbc > can-protocol/protocol.dbc`"
    );
}

#[test]
fn parser_sees_a_changed_signal() {
    // The check can fail: a DBC whose signal moved by one bit does not match.
    let moved = DBC.replacen("SG_ q1_rad : 16|23", "SG_ q1_rad : 17|23", 1);
    assert_ne!(moved, DBC);
    let line = moved.lines().find(|l| l.contains("SG_ q1_rad")).unwrap();
    assert_eq!(parse_sg(line).start, 17);
    assert_ne!(
        parse_sg(line).start,
        DEFS[can_protocol::FrameKind::JointStateArm1 as usize].signals[2].start_bit
    );
}

/// The quoted text of the `CM_ <kind> <id> <name>` line, if there is one.
fn comment<'a>(prefix: &str) -> Option<&'a str> {
    DBC.lines()
        .find_map(|l| l.strip_prefix(prefix))
        .map(|r| r.trim().trim_end_matches(';').trim_matches('"'))
}

#[test]
fn every_message_and_signal_has_a_comment_with_unit_and_sender() {
    for d in &DEFS {
        let sender = match d.sender {
            can_protocol::Sender::Hil => "HIL",
            can_protocol::Sender::Controller => "CTRL",
        };
        let m = comment(&format!("CM_ BO_ {} ", d.id.as_raw()))
            .unwrap_or_else(|| panic!("no comment on message {}", d.name));
        assert!(m.contains(&format!("Sent by {sender}")), "{}: {m}", d.name);
        for s in d.signals {
            let what = format!("{}.{}", d.name, s.name);
            assert!(
                can_protocol::dbc::signal_what(d.kind, s.name).is_some(),
                "signal {what} has no description in can_protocol::dbc::signal_what"
            );
            let c = comment(&format!("CM_ SG_ {} {} ", d.id.as_raw(), s.name))
                .unwrap_or_else(|| panic!("no comment on signal {what}"));
            assert!(c.contains(&format!("Sent by {sender}.")), "{what}: {c}");
            if s.unit.is_empty() {
                assert!(c.contains("no unit"), "{what}: {c}");
            } else {
                assert!(c.contains(&format!("in {}", s.unit)), "{what}: {c}");
            }
        }
    }
}

#[test]
fn bus_attributes_give_can_fd_and_both_bit_rates() {
    let (_, global) = parse();
    for want in [
        "BusType \"CAN FD\"".to_string(),
        format!("Baudrate {}", can_protocol::bus_load::NOMINAL_BPS),
        format!("BaudrateCANFD {}", can_protocol::bus_load::DATA_BPS),
    ] {
        assert!(global.contains(&want), "{want} missing in {global:?}");
    }
    assert_eq!(can_protocol::bus_load::NOMINAL_BPS, 1_000_000);
    assert_eq!(can_protocol::bus_load::DATA_BPS, 5_000_000);
}

#[test]
fn invalid_marker_is_the_sna_value_description() {
    let mut n = 0;
    for d in &DEFS {
        for s in d.signals {
            let line = DBC
                .lines()
                .find(|l| l.starts_with(&format!("VAL_ {} {} ", d.id.as_raw(), s.name)));
            match s.invalid_marker() {
                Some(raw) => {
                    n += 1;
                    let line = line.unwrap_or_else(|| panic!("{}.{}: no SNA", d.name, s.name));
                    assert!(
                        line.contains(&format!(" {raw} \"SNA\"")),
                        "{}.{}: {line}",
                        d.name,
                        s.name
                    );
                    // The marker is outside the valid range, so SNA is no plausible value.
                    assert!((raw as f64) * s.factor + s.offset < s.min);
                }
                // The step cost's "not available" is the top of its range, not a marker outside it.
                None if matches!(
                    s.name,
                    "step_mean_cycles" | "step_max_cycles" | "steps_over_budget"
                ) =>
                {
                    let na = can_protocol::STEP_COST_NOT_AVAILABLE;
                    assert!(
                        line.is_some_and(|l| l.contains(&format!(" {na} \"SNA\""))),
                        "{}.{}: no SNA at {na}",
                        d.name,
                        s.name
                    );
                }
                None => assert!(
                    line.is_none_or(|l| !l.contains("SNA")),
                    "{}.{} has no invalid marker",
                    d.name,
                    s.name
                ),
            }
        }
    }
    assert!(n >= 30, "{n} signals with an invalid marker");
}
