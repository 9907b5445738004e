//! Recordings: `hil decode` turns frames.log into physical signals that agree with trace.csv
//! and flags damaged frames; `hil replay` reproduces a run's TorqueCmd frames bit for bit with
//! the same controller, exits non-zero naming the first differing cycle with another, and plays
//! a recording onto a bus to a node in another thread.

use can_protocol::{FrameKind, Message, RawFrame, Telemetry, DEFS};
use host_hil::bus::inproc::InProcBus;
use host_hil::link::candump::{self, Logged};
use host_hil::link::sil::{run_node, StopWhen};
use host_hil::tools::replay::{compare, play, Pace};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

mod support;
use support::{hil, text};

/// One short compensated run, shared by the tests: its case folder.
fn run_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("hil-recording-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let o = hil(&[
            "run",
            "--compensation",
            "on",
            "--duration",
            "0.3",
            "--settle",
            "0",
            "--quiet",
            "--out",
            d.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        d.join("compensation_on")
    })
}

fn read_csv(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let t = std::fs::read_to_string(p).unwrap();
    let mut lines = t.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .collect();
    (head, rows)
}

fn col(head: &[String], name: &str) -> usize {
    head.iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn decode_gives_every_signal_on_the_trace_time_base() {
    let d = run_dir();
    let out = d.join("signals.csv");
    let o = hil(&[
        "decode",
        d.join("frames.log").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (head, rows) = read_csv(&out);
    for def in &DEFS {
        for s in def.signals {
            col(&head, &format!("{}.{}", def.name, s.name));
        }
    }
    let n_log = std::fs::read_to_string(d.join("frames.log"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows.len(), n_log, "one row per frame");
    assert!(rows.iter().all(|r| r.len() == head.len()));
    let (cf, ce, cd) = (col(&head, "frame"), col(&head, "e2e"), col(&head, "decode"));
    assert!(
        rows.iter().all(|r| r[ce] == "ok" && r[cd] == "ok"),
        "clean run"
    );
    // One time per cycle: (cycle − 1) ms, the start-up set of wire cycle 0 at −1 ms.
    let (ct, ccy) = (col(&head, "t_s"), col(&head, "cycle"));
    let starts: Vec<(&str, &str)> = rows
        .iter()
        .filter(|r| r[cf] == "CycleStart")
        .map(|r| (r[ccy].as_str(), r[ct].as_str()))
        .collect();
    assert_eq!(starts[0], ("0", "-0.001000"));
    assert_eq!(starts[1], ("1", "0.000000"));
    assert_eq!(starts[2], ("2", "0.001000"));
    let mut ts: Vec<&str> = starts.iter().map(|s| s.1).collect();
    ts.dedup();
    assert_eq!(ts.len(), starts.len(), "two cycles share a t_s");
    // The host node has no step cost: "no value" (SNA), not 65535.
    let step = col(&head, "Status.step_mean_cycles");
    let status: Vec<&Vec<String>> = rows.iter().filter(|r| r[cf] == "Status").collect();
    assert!(!status.is_empty());
    assert!(status.iter().all(|r| r[step] == "nan"), "{:?}", status[0]);

    // Merged with trace.csv on t_s: the same cycle, no duplicate time.
    let (trace_head, trace) = read_csv(&d.join("trace.csv"));
    let (tt, tl, tu) = (
        col(&trace_head, "t_s"),
        col(&trace_head, "lambda_n"),
        col(&trace_head, "u1_nm"),
    );
    let by_t: std::collections::HashMap<String, &Vec<String>> = trace
        .iter()
        .map(|r| (format!("{:.3}", r[tt].parse::<f64>().unwrap()), r))
        .collect();
    let (cl, cu) = (col(&head, "Forces.lambda_n"), col(&head, "TorqueCmd.u1_nm"));
    let (mut n_lambda, mut n_u) = (0, 0);
    for r in &rows {
        let t = format!("{:.3}", r[ct].parse::<f64>().unwrap());
        let Some(tr) = by_t.get(&t) else {
            assert_eq!(
                r[ccy], "0",
                "a row of cycle {} has no trace row at {t}",
                r[ccy]
            );
            continue;
        };
        if r[cf] == "Forces" {
            let (a, b): (f64, f64) = (r[cl].parse().unwrap(), tr[tl].parse().unwrap());
            assert!(
                (a - b).abs() <= 0.5e-3 + 1e-9,
                "t {t}: lambda {a} vs trace {b}"
            );
            n_lambda += 1;
        }
        if r[cf] == "TorqueCmd" {
            let (a, b): (f64, f64) = (r[cu].parse().unwrap(), tr[tu].parse().unwrap());
            // The same quantised value; trace.csv prints the f32 the plant applied.
            assert!((a - b).abs() <= 1e-5, "t {t}: u1 {a} vs trace {b}");
            n_u += 1;
        }
    }
    assert_eq!((n_lambda, n_u), (300, 300));

    // One row per cycle: every frame of the cycle side by side, on the same time base.
    let per = d.join("cycles.csv");
    let o = hil(&[
        "decode",
        d.join("frames.log").to_str().unwrap(),
        "--per-cycle",
        "--out",
        per.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (ph, pr) = read_csv(&per);
    assert_eq!(pr.len(), starts.len(), "one row per cycle");
    let (pt, pu, pl, pe, prej) = (
        col(&ph, "t_s"),
        col(&ph, "TorqueCmd.u1_nm"),
        col(&ph, "Forces.lambda_n"),
        col(&ph, "Telemetry.e_m"),
        col(&ph, "rejected"),
    );
    let pc = col(&ph, "cycle");
    for r in &pr[1..] {
        let tr = by_t[&format!("{:.3}", r[pt].parse::<f64>().unwrap())];
        let (a, b): (f64, f64) = (r[pu].parse().unwrap(), tr[tu].parse().unwrap());
        assert!((a - b).abs() <= 1e-5, "{r:?}");
        assert!(!r[pl].is_empty(), "{r:?}");
        // Telemetry is sent in even cycles (the frame table's schedule).
        let even = r[pc].parse::<u32>().unwrap() % 2 == 0;
        assert_eq!(!r[pe].is_empty(), even, "{r:?}");
        assert_eq!(r[prej], "0");
    }
}

#[test]
fn decode_flags_damaged_repeated_and_sna_frames() {
    let d = std::env::temp_dir().join(format!("hil-decode-bad-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let tel = Message::Telemetry(Telemetry {
        e_m: f32::NAN,
        ed_m_s: 0.25,
        e_lambda_n: -1.5,
        e_fi_n: [0.0; 4],
    })
    .encode(7)
    .frame;
    let mut data = tel.data().to_vec();
    data[5] ^= 0x10;
    let bad = RawFrame::new(tel.id(), &data).unwrap();
    let mut log = Vec::new();
    for (t, f) in [(0.0, tel), (0.001, tel), (0.002, bad)] {
        log.extend_from_slice(candump::line(t, "vcan0", &f).as_bytes());
    }
    std::fs::write(d.join("frames.log"), log).unwrap();
    let out = d.join("s.csv");
    let o = hil(&[
        "decode",
        d.join("frames.log").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (head, rows) = read_csv(&out);
    std::fs::remove_dir_all(&d).ok();
    let (e, l) = (
        col(&head, "Telemetry.e_m"),
        col(&head, "Telemetry.e_lambda_n"),
    );
    let (cf, ce, cd) = (col(&head, "frame"), col(&head, "e2e"), col(&head, "decode"));
    assert_eq!(
        [&rows[0][cf], &rows[0][ce], &rows[0][cd]],
        ["Telemetry", "ok", "InvalidSignal"]
    );
    assert_eq!(rows[0][e], "nan", "the invalid marker is no number");
    assert_eq!(rows[0][l], "-1.500");
    assert_eq!(rows[1][ce], "repeated");
    assert_eq!([&rows[2][ce], &rows[2][cd]], ["corrupted", "BadCrc"]);
    // No CycleStart in this recording: its own time base, no cycle.
    let (ct, ccy, clog) = (
        col(&head, "t_s"),
        col(&head, "cycle"),
        col(&head, "log_t_s"),
    );
    assert_eq!(
        [&rows[1][ct], &rows[1][ccy], &rows[1][clog]],
        ["0.001000", "", "0.001000"]
    );
    assert!(text(&o.stderr).contains("BadCrc"), "{}", text(&o.stderr));
}

#[test]
fn replay_reproduces_the_run_and_names_the_first_difference() {
    let d = run_dir();
    let log = d.join("frames.log");
    let o = hil(&["replay", log.to_str().unwrap()]);
    let out = text(&o.stdout);
    assert!(o.status.success(), "{out}{}", text(&o.stderr));
    assert!(out.contains("301 recorded TorqueCmd cycles"), "{out}");
    assert!(
        out.contains("301 identical, 0 differ, 0 missing, 0 extra"),
        "{out}"
    );

    // Another controller (a different contact-force set point) answers differently.
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("config.json")).unwrap()).unwrap();
    cfg["controller"]["lambda_d_n"] = serde_json::json!(10.5);
    let changed = d.join("changed.json");
    std::fs::write(&changed, cfg.to_string()).unwrap();
    let o = hil(&[
        "replay",
        log.to_str().unwrap(),
        "--config",
        changed.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    assert!(out.contains("first mismatch at cycle 1:"), "{out}");
    assert!(err.contains("first: cycle 1"), "{err}");

    // A recorded TorqueCmd with a damaged byte: named as rejected, and left out of the
    // torque difference (it has none).
    let log_text = std::fs::read_to_string(&log).unwrap();
    let at = log_text.find(" 110##").unwrap() + " 110##".len() + 4;
    let mut bytes = log_text.into_bytes();
    bytes[at] = if bytes[at] == b'0' { b'1' } else { b'0' };
    let bad = d.join("bad-torque.log");
    std::fs::write(&bad, bytes).unwrap();
    let o = hil(&[
        "replay",
        bad.to_str().unwrap(),
        "--config",
        d.join("config.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let out = text(&o.stdout);
    assert!(out.contains("1 differ"), "{out}");
    assert!(out.contains("recorded frame rejected: BadCrc"), "{out}");
    assert!(
        out.contains("1 differing cycles have a frame a receiver rejects"),
        "{out}"
    );
    assert!(!out.contains("largest torque difference"), "{out}");

    // A recording that lost a TorqueCmd line: the replay's answer is extra.
    let trimmed: String = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| !l.contains(" 110##") || !l.starts_with("(0.100000)"))
        .map(|l| format!("{l}\n"))
        .collect();
    let cut = d.join("cut.log");
    std::fs::write(&cut, trimmed).unwrap();
    let o = hil(&[
        "replay",
        cut.to_str().unwrap(),
        "--config",
        d.join("config.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stdout).contains("0 differ, 0 missing, 1 extra"),
        "{}",
        text(&o.stdout)
    );
}

/// Play the recording to a SIL node in its own thread over the in-process bus, as onto a CAN
/// interface: the same TorqueCmd frames, lockstep or paced.
fn play_to_thread_node(rec: &[Logged], pace: Pace) -> host_hil::tools::replay::Comparison {
    let (mut a, mut b) = InProcBus::pair();
    let scn = host_hil::run::output::read_scenario(&run_dir().join("config.json")).unwrap();
    let stop = StopWhen::default();
    let flag = stop.flag.clone();
    let node = std::thread::spawn(move || {
        run_node(
            &mut b,
            scn.controller,
            ctrl_node::NodeConfig {
                supervisor: scn.supervisor,
                ..Default::default()
            },
            host_hil::link::transport::node_clock(host_hil::link::transport::TimingKind::Lockstep),
            &stop,
        )
        .unwrap()
    });
    let got = play(&mut a, rec, pace, Duration::from_millis(500)).unwrap();
    // Stop the node before its bus goes away (its next send would fail).
    flag.store(true, std::sync::atomic::Ordering::Relaxed);
    node.join().unwrap();
    drop(a);
    compare(rec, &got)
}

#[test]
fn play_onto_a_bus_reaches_a_node_in_another_thread() {
    let (rec, skipped) = candump::read(&run_dir().join("frames.log")).unwrap();
    assert_eq!(skipped, 0);
    for pace in [Pace::Lockstep, Pace::Rate(10.0)] {
        let c = play_to_thread_node(&rec, pace);
        assert!(c.identical(), "{pace:?}: {c:?}");
        assert_eq!(c.recorded, 301, "{pace:?}");
    }
    // Without the sensor frames of one cycle the node has nothing to answer there.
    let k = 150;
    let holed: Vec<Logged> = rec
        .iter()
        .filter(|l| {
            !(l.t_us == k * 1000
                && FrameKind::from_id(l.frame.id()) == Some(FrameKind::JointStateArm2))
        })
        .copied()
        .collect();
    let c = play_to_thread_node(&holed, Pace::Lockstep);
    assert!(!c.identical());
    assert_eq!(c.first.map(|m| m.cycle), Some(k as u32 + 1), "{c:?}");
    assert!(c.first.unwrap().replayed.is_none());
}
